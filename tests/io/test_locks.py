"""Two runs, one folder: ``collect``, ``train`` and ``reproduce`` hold an advisory lock on their
output folder; a second process waits (saying for whom) and then carries on from what the first
left, so no file has two writers and no demonstration is lost or doubled; a killed holder leaves
no stale lock. Every test waits on a state (a line its subprocess prints), never on a clock."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

from demoformer.data.store import read_task_file
from demoformer.errors import UserError
from demoformer.io.lock import folder_lock, lock_holder

HOLD = """import signal, sys
from demoformer.io.lock import folder_lock
signal.signal(signal.SIGTERM, lambda *_: sys.exit(0))
with folder_lock(sys.argv[1], "holder"):
    print("held", flush=True)
    while True:
        signal.pause()
"""


def _holder(folder) -> subprocess.Popen:
    """A process that holds ``folder``'s lock until ``_release``."""
    return subprocess.Popen([sys.executable, "-c", HOLD, str(folder)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip


def _release(holder: subprocess.Popen) -> int:
    """End ``holder`` normally (a signal, not the end of a pipe: the forked commands of a test
    hold copies of the test process's pipes); its exit status."""
    holder.terminate()
    return holder.wait()


def _wait_held(proc: subprocess.Popen) -> None:
    assert proc.stdout.readline() == "held\n"


def _wait_for_waiting(proc, folder) -> str:
    """The line in which ``proc`` (a ``subprocess.Popen`` or a ``Forked`` child) says that it
    waits for ``folder`` (read as it comes)."""
    for line in proc.stderr:
        if "waiting for it to finish" in line:
            assert str(folder) in line
            return line
    raise AssertionError(f"exited ({proc.wait()}) without waiting for {folder}")


def test_second_holder_waits_for_the_first_then_goes_on(tmp_path):
    out = tmp_path / "out"
    first = _holder(out)
    _wait_held(first)
    assert lock_holder(out) == f"pid {first.pid} (holder)"
    second = _holder(out)
    assert f"in use by pid {first.pid} (holder)" in _wait_for_waiting(second, out)
    assert second.poll() is None  # blocked, not gone
    assert _release(first) == 0
    _wait_held(second)
    assert _release(second) == 0
    assert lock_holder(out) is None


def test_killed_holder_leaves_no_stale_lock(tmp_path):
    out = tmp_path / "out"
    holder = _holder(out)
    _wait_held(holder)
    holder.kill()
    holder.wait()
    assert (out / ".demoformer.lock").exists() and lock_holder(out) is None
    with folder_lock(out, "next"):
        assert lock_holder(out) == f"pid {os.getpid()} (next)"


def test_lock_is_reentrant_and_a_refused_run_leaves_no_folder(tmp_path):
    with folder_lock(tmp_path / "a", "outer"), folder_lock(tmp_path / "a", "inner"):
        (tmp_path / "a" / "file").write_text("x")
    assert (tmp_path / "a" / "file").exists()
    with pytest.raises(UserError), folder_lock(tmp_path / "b", "refused"):
        raise UserError("bad input")
    assert not (tmp_path / "b").exists()


@pytest.mark.parametrize("stage", ["train", "reproduce"])
def test_train_and_reproduce_wait_for_a_held_folder(stage, tmp_path, forked_command):
    out = tmp_path / "out"
    holder = _holder(out)
    _wait_held(holder)
    argv = ["--set", f"pretrain.out={out}"] if stage == "train" else ["--out", str(out)]
    proc = forked_command(stage, "--profile", "smoke", *argv, capture=True)
    try:
        _wait_for_waiting(proc, out)
        assert sorted(p.name for p in out.iterdir()) == [".demoformer.lock"]  # nothing written
    finally:
        proc.kill()
        _release(holder)


@pytest.mark.sim
def test_two_collections_into_one_folder_neither_lose_nor_double(tmp_path, forked_command):
    out = tmp_path / "data"
    holder = _holder(out)
    _wait_held(holder)
    cmd = ["collect", "--tasks", "reach-v3", "--num-demos", "3", "--workers", "1", "--out", out]
    procs = [forked_command(*cmd, capture=True) for _ in range(2)]
    for proc in procs:
        _wait_for_waiting(proc, out)
    _release(holder)
    outputs = [proc.stdout.read() for proc in procs]
    assert [proc.wait() for proc in procs] == [0, 0]
    assert sorted(outputs) == [
        f"added 0 demonstrations to 1 tasks in {out}\n",
        f"added 3 demonstrations to 1 tasks in {out}\n",
    ]
    demos, _ = read_task_file(out / "reach-v3.hdf5")
    assert [d.seed for d in demos] == [0, 1, 2]
