"""A dataset folder checked against itself: an unreadable or stale ``dataset.json`` is rebuilt
from the task files (the files are the truth) with a warning, and ``demoformer info --check``
reads every demonstration and names each bad one."""

from __future__ import annotations

import json

import h5py
import numpy as np
import pytest

from demoformer.cli import main
from demoformer.data.index import INDEX_NAME, build_index, load_index, write_index
from demoformer.data.store import Demo, task_file, write_task_file

TASKS = ("reach-v3", "push-v3")


def _demo(task: str, seed: int, steps: int) -> Demo:
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(steps, 39)).astype(np.float32)
    actions = rng.uniform(-1, 1, size=(steps, 4)).astype(np.float32)
    return Demo(obs, actions, np.zeros(steps, np.float32), seed, task)


@pytest.fixture
def data(tmp_path):
    """Two task files of three synthetic demonstrations each, with their index."""
    for task in TASKS:
        demos = [_demo(task, s, 5 + s) for s in range(3)]
        write_task_file(task_file(tmp_path, task), task, demos, {"attempts": 3})
    write_index(tmp_path)
    return tmp_path


@pytest.mark.parametrize("damage", ["garbage", "stale", "missing"])
def test_bad_index_is_rebuilt_from_the_files_with_a_warning(damage, data, capsys):
    index = data / INDEX_NAME
    good = json.loads(index.read_text())
    if damage == "garbage":
        index.write_bytes(b"\x00{not json")
    elif damage == "stale":
        index.write_text(json.dumps(good | {"tasks": {"reach-v3": good["tasks"]["reach-v3"]}}))
    else:
        index.unlink()
    assert load_index(data) == good == build_index(data)
    assert "rebuilt it from the task files" in capsys.readouterr().err
    assert json.loads(index.read_text()) == good
    load_index(data)
    assert capsys.readouterr().err == ""  # sound now: no warning


def test_info_check_passes_a_sound_dataset(data, capsys):
    assert main(["info", str(data), "--check"]) == 0
    assert "checked 6 demonstrations of 2 tasks" in capsys.readouterr().out


def _damage(path, group: str, **changes) -> None:
    with h5py.File(path, "r+") as f:
        for key, value in changes.items():
            if key in ("seed", "length"):
                f[group].attrs[key] = value
            else:
                f[group][key][0, 0] = value


@pytest.mark.parametrize(
    ("changes", "says"),
    [
        ({"obs": np.nan}, "demo_00001: obs holds NaN or infinite values"),
        ({"actions": 3.0}, "demo_00001: actions outside [-1, 1]"),
        ({"seed": 0}, "seed 0 is also episode demo_00000's"),
        ({"seed": 1_000_000_005}, "demo_00001: seed 1000000005 lies in the evaluation range"),
        ({"length": 99}, "demo_00001: length attribute 99 but 6 steps"),
    ],
)
def test_info_check_names_the_bad_demonstration(changes, says, data, capsys):
    path = task_file(data, "push-v3")
    _damage(path, "demo_00001", **changes)
    assert main(["info", str(data), "--check"]) == 2
    err = capsys.readouterr().err
    problems = [line for line in err.splitlines() if line.startswith("demoformer: check: ")]
    assert len(problems) == 1 and str(path) in problems[0] and says in problems[0], err
    assert err.strip().splitlines()[-1].endswith("1 problems found (listed above)")


def test_info_check_names_a_truncated_file(data, capsys):
    path = task_file(data, "reach-v3")
    path.write_bytes(path.read_bytes()[:200])
    assert main(["info", str(data), "--check"]) == 2
    assert "reach-v3.hdf5: not a readable" in capsys.readouterr().err
