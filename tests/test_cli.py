"""The command line: one-line errors with exit status 2, corrupt files refused and left alone,
options generated from the configuration tree, and a light ``demoformer tasks``."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import h5py
import pytest

from demoformer.cli import main
from demoformer.data.index import dataset_info
from demoformer.data.store import read_task_file, read_task_lengths, task_file


@pytest.mark.sim
def test_info_reports_per_task(small_data, capsys):
    rows = {r["task"]: r for r in dataset_info(small_data)}
    path = task_file(small_data, "reach-v3")  # lengths from attributes match the arrays
    assert read_task_lengths(path)[0] == [d.length for d in read_task_file(path)[0]]
    assert rows["reach-v3"]["demos"] == 6 and rows["reach-v3"]["expert_success"] > 0.5
    assert main(["info", str(small_data)]) == 0
    assert "button-press-v3" in capsys.readouterr().out


def _exit_code_and_error(argv, capsys) -> tuple[int, str]:
    code = main(argv)
    err = capsys.readouterr().err.strip()
    return code, err


@pytest.mark.parametrize(
    "argv, message",
    [
        (
            ["collect", "--tasks", "pick-plase", "--num-demos", "2", "--out", "{tmp}/x"],
            "did you mean",
        ),
        (["collect", "--tasks", "reach", "--num-demos", "0", "--out", "{tmp}/x"], "at least 1"),
        (
            ["collect", "--tasks", "reach-v3", "--num-demos", "2", "--out", "{tmp}/file"],
            "not a folder",
        ),
        (
            ["collect", "--tasks", "reach-v3", "--num-demos", "2", "--out", "/proc/demoformer"],
            "cannot create",
        ),
        (["tasks", "--setting", "within-pushh"], "did you mean within-push"),
    ],
)
def test_bad_input_is_one_line_and_exit_2(argv, message, tmp_path, capsys):
    (tmp_path / "file").write_text("x")
    code, err = _exit_code_and_error([a.replace("{tmp}", str(tmp_path)) for a in argv], capsys)
    assert code == 2 and message in err and len(err.splitlines()) == 1


def _corrupt(kind: str, path):
    if kind == "truncated":
        data = path.read_bytes()
        path.write_bytes(data[: len(data) // 2])
    elif kind == "not-hdf5":
        path.write_text("this is not HDF5")
    else:
        with h5py.File(path, "a") as f:
            f.attrs["schema_version"] = 99


@pytest.mark.parametrize(
    "kind, message",
    [
        ("truncated", "not a readable"),
        ("not-hdf5", "not a readable"),
        ("schema", "schema version 99"),
    ],
)
@pytest.mark.sim
def test_corrupt_files_are_refused_and_left_alone(kind, message, tmp_path, small_data, capsys):
    out = tmp_path / "data"
    out.mkdir()
    path = task_file(out, "reach-v3")
    path.write_bytes(task_file(small_data, "reach-v3").read_bytes())
    _corrupt(kind, path)
    before = path.read_bytes()
    argv = ["collect", "--tasks", "reach-v3", "--num-demos", "8", "--out", str(out)]
    code, err = _exit_code_and_error(argv, capsys)
    assert code == 2 and message in err and len(err.splitlines()) == 1
    assert main(["info", str(out)]) == 2
    assert path.read_bytes() == before


def test_tasks_command_the_data_store_and_scripted_collection_do_not_import_torch():
    code = "\n".join(
        [
            "import sys",
            "from demoformer.cli import main",
            "main(['tasks'])",
            "print('torch' in sys.modules)",
            "import demoformer.data.store",  # records provenance: the torch version, not torch
            "print('torch' in sys.modules)",
            "from demoformer.data.collect import collect",  # its worker processes import this
            "from demoformer.experts import make_expert",
            "make_expert('reach-v3')",
            "print('torch' in sys.modules)",
        ]
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip().splitlines()[-3:] == ["False", "False", "False"]


def test_study_scripts_end_bad_input_with_one_line_and_exit_2(tmp_path):
    script = Path(__file__).parents[1] / "studies" / "variance.py"
    out = subprocess.run([sys.executable, str(script), str(tmp_path / "none")],
                         capture_output=True, text=True)  # fmt: skip
    assert out.returncode == 2 and out.stderr.count("\n") == 1
    assert out.stderr.startswith("variance.py: error: ") and "results.csv" in out.stderr
