"""A disk that fills up midway, at each stage that writes (collection, pre-training checkpoints,
fine-tuning, evaluation with its video, the report): a one-line error saying the disk is full,
exit status 2, no partial file under a final name, and the same result as an undisturbed run once
space is freed. On a real small file system (a tmpfs, where this machine lets root mount one)
and with ``ENOSPC`` injected at the middle one of a stage's atomic writes."""

from __future__ import annotations

import csv
import errno
import json
import os
import shutil
import subprocess

import imageio.v2 as imageio
import pytest
from matplotlib.image import imread

from demoformer.cli import main
from demoformer.data.store import Demo, read_task_file, task_file, write_task_file
from demoformer.io import atomic
from demoformer.io.tensors import load_tensors

TINY = ["--set", "policy.d_model=32", "--set", "policy.max_demo_tokens=32"]
LOGS = ("metrics.jsonl", "events.out.tfevents")
"""Append-only logs: a resumed run cuts them back to what its saved state had seen."""


def _sets(**values) -> list[str]:
    return [a for k, v in values.items() for a in ("--set", f"{k.replace('__', '.')}={v}")]


def _argv(stage: str, out, inputs) -> list[str]:
    """The command of ``stage`` writing into ``out``."""
    data, run = inputs["data"], inputs["run"]
    if stage == "collect":
        return ["collect", "--tasks", "reach-v3,button-press-v3", "--num-demos", "2",
                "--workers", "1", "--out", str(out)]  # fmt: skip
    if stage == "train":
        return ["train", "--resume", *TINY, *_sets(
            pretrain__data=data, pretrain__out=out, pretrain__setting="reach-to-pick-place",
            pretrain__tasks="reach-v3,button-press-v3", pretrain__steps=8, pretrain__eval_every=4,
            pretrain__validation__demos=2, pretrain__validation__heldout=2,
            pretrain__validation__steps=3, pretrain__batch_size=4,
            pretrain__reptile__inner_batch_size=4, pretrain__reptile__inner_steps=2)]  # fmt: skip
    if stage == "finetune":
        return ["finetune", *TINY, *_sets(adapt__init="random", adapt__task="reach-v3",
                adapt__num_demos=2, adapt__steps=5, adapt__data=data, adapt__out=out)]  # fmt: skip
    if stage == "evaluate":
        videos = _sets(eval__video=1, eval__video_size=64)
        return ["evaluate", "--run", str(run), "--out", str(out), *videos,
                *_sets(eval__episodes=2, eval__max_steps=8)]  # fmt: skip
    shutil.copy(inputs["results"], out / "results.csv")
    return ["report", str(out)]


def _result(stage: str, out):
    """What a stage produced, to compare with an undisturbed run."""
    if stage == "collect":
        found = {}
        for path in sorted(out.glob("*.hdf5")):
            demos, _ = read_task_file(path)
            found[path.name] = [(d.seed, d.obs.tobytes(), d.actions.tobytes()) for d in demos]
        return found
    if stage in ("train", "finetune"):
        return {k: v.numpy().tobytes() for k, v in load_tensors(out / "model.safetensors").items()}
    if stage == "evaluate":
        result = json.loads((out / "eval.json").read_text())
        assert list(out.glob("videos/*.mp4"))
        return {k: v for k, v in result.items() if not k.startswith(("timing", "wall"))}
    return (out / "REPORT.md").read_text()


def _check_complete(out) -> None:
    """Every file under a final name is whole: readable by its own reader; no temporary left."""
    for path in out.rglob("*"):
        if path.is_dir() or path.name.startswith(".demoformer") or path.name.startswith(LOGS):
            continue
        assert atomic.TMP_MARK not in path.name, f"temporary file left: {path}"
        if path.suffix == ".json":
            json.loads(path.read_text())
        elif path.suffix == ".hdf5":
            read_task_file(path)
        elif path.suffix == ".safetensors":
            load_tensors(path)
        elif path.suffix == ".mp4":
            assert imageio.get_reader(path).count_frames() > 0
        elif path.suffix == ".png":
            assert imread(path).size > 0
        elif path.suffix == ".csv":
            assert list(csv.DictReader(path.open()))
        else:
            path.read_text()


SHORT_DEMO = 4
"""Steps kept of the evaluated run's demonstrations: its video replays one (each frame is a
software rendering), and a short one writes the same files."""


def _short_demos(small_data, out):
    """A dataset of reach's first two demonstrations cut to their first ``SHORT_DEMO`` steps."""
    demos, _ = read_task_file(task_file(small_data, "reach-v3"))
    cut = [Demo(d.obs[:SHORT_DEMO], d.actions[:SHORT_DEMO], d.rewards[:SHORT_DEMO], d.seed,
                d.task) for d in demos[:2]]  # fmt: skip
    out.mkdir()
    write_task_file(task_file(out, "reach-v3"), "reach-v3", cut, {})
    return out


@pytest.fixture(scope="module")
def inputs(small_data, tmp_path_factory):
    """A fine-tuned run to evaluate (on short demonstrations) and a results table to report on,
    on the ordinary disk."""
    tmp = tmp_path_factory.mktemp("inputs")
    run = tmp / "run"
    short = _short_demos(small_data, tmp / "short")
    assert main(_argv("finetune", run, {"data": short, "run": None})) == 0
    results = tmp / "results.csv"
    with results.open("w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["setting", "init", "arch", "k", "seed", "task", "success_rate",
                         "ci_low", "ci_high", "mean_return", "episodes"])  # fmt: skip
        for i, (init, arch) in enumerate([("random", "transformer"), ("reptile", "transformer")]):
            for k in (1, 5):
                writer.writerow(["reach-to-pick-place", init, arch, k, 0, "pick-place-v3",
                                 0.1 * i + 0.05 * k, 0.0, 0.9, 10.0 * k, 20])  # fmt: skip
    return {"data": small_data, "run": run, "results": results}


_REFERENCE: dict[str, tuple] = {}


def _reference(stage, inputs, tmp_path_factory, monkeypatch):
    """The stage's undisturbed result, and how many atomic writes it made."""
    if stage not in _REFERENCE:
        out = tmp_path_factory.mktemp(f"reference-{stage}")
        calls = []
        real = atomic._fsync
        with monkeypatch.context() as m:
            m.setattr(atomic, "_fsync", lambda path: (calls.append(path), real(path)))
            assert main(_argv(stage, out, inputs)) == 0
        size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
        _REFERENCE[stage] = (_result(stage, out), len(calls), size)
    return _REFERENCE[stage]


@pytest.fixture
def small_disk(tmp_path):
    """A 64 MiB tmpfs (root only); skipped where it cannot be mounted (the injected variant
    covers the same cases)."""
    mount = tmp_path / "disk"
    mount.mkdir()
    if os.geteuid() != 0 or not shutil.which("mount"):
        pytest.skip("mounting a small file system needs root; the injected ENOSPC tests cover it")
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=64m", "tmpfs", str(mount)],
                          capture_output=True)  # fmt: skip
    if done.returncode:
        pytest.skip(f"cannot mount a tmpfs here ({done.stderr.decode().strip()})")
    yield mount
    subprocess.run(["umount", "-l", str(mount)], check=False)


def _fill(disk, keep: int):
    """Fill ``disk`` but for ``keep`` bytes; returns the ballast file (delete it to free)."""
    ballast = disk / "ballast"
    with ballast.open("wb") as f:
        os.posix_fallocate(f.fileno(), 0, atomic.free_bytes(disk) - keep)
    return ballast


def _fails_full(argv, capsys) -> None:
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err and err.count("demoformer: error: ") == 1
    message = err.split("demoformer: error: ")[1].splitlines()[0]  # (after any progress bar)
    assert "disk full (no space left on device)" in message


STAGES = ["collect", "train", "finetune", "evaluate", "report"]


def _full_disk(disk, request, tmp_path, monkeypatch, writes: int, size: int):
    """An output folder on a disk that fills up midway through the stage, and the function that
    frees space: a tmpfs filled to leave half of what the stage writes, or ``ENOSPC`` from the
    middle one of its atomic writes on."""
    if disk == "tmpfs":
        mount = request.getfixturevalue("small_disk")
        (mount / "out").mkdir()
        return mount / "out", _fill(mount, keep=max(size // 2, 4096)).unlink
    calls, real = [], atomic._fsync

    def full_after_half(path):
        calls.append(path)
        if len(calls) > writes // 2:  # the disk fills at the middle write and stays full
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        real(path)

    monkeypatch.setattr(atomic, "_fsync", full_after_half)
    (tmp_path / "out").mkdir()
    return tmp_path / "out", monkeypatch.undo


@pytest.mark.sim
@pytest.mark.parametrize("stage", STAGES)
@pytest.mark.parametrize("disk", ["tmpfs", "injected"])
def test_full_disk_fails_cleanly_then_resumes(
    disk, stage, inputs, request, tmp_path, tmp_path_factory, monkeypatch, capsys
):
    expected, writes, size = _reference(stage, inputs, tmp_path_factory, monkeypatch)
    out, free_space = _full_disk(disk, request, tmp_path, monkeypatch, writes, size)
    _fails_full(_argv(stage, out, inputs), capsys)
    _check_complete(out)
    free_space()
    assert main(_argv(stage, out, inputs)) == 0
    assert _result(stage, out) == expected
