"""The resumable demonstration collector: successful episodes only, identical files for any
number of workers or interruptions."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from demoformer.data.collect import collect
from demoformer.data.store import read_task_file, task_file
from demoformer.envs.factory import make_env, reset_to_seed

pytestmark = pytest.mark.sim


def test_collect_writes_successful_demos(small_data):
    demos, attrs = read_task_file(task_file(small_data, "reach-v3"))
    assert len(demos) == 6 and attrs["schema_version"] == 1 and attrs["task"] == "reach-v3"
    assert "metaworld" in attrs["package_versions"]
    env = make_env("reach-v3")
    for d in demos:
        assert d.obs.shape == (d.length, 39) and d.actions.shape == (d.length, 4)
        assert np.abs(d.actions).max() <= 1.0
        assert np.array_equal(reset_to_seed(env, d.seed), d.obs[0])
    # the last step of a demonstration is its first success: replay and check
    d = demos[0]
    reset_to_seed(env, d.seed)
    successes = [env.step(a)[4]["success"] for a in d.actions]
    assert successes[-1] == 1.0 and not any(successes[:-1])


def test_top_up_and_worker_count_give_identical_files(tmp_path, small_data):
    a, b = tmp_path / "a", tmp_path / "b"
    collect(["reach-v3"], a, num_demos=3, workers=1, progress_bar=False)
    assert collect(["reach-v3"], a, num_demos=3, workers=1, progress_bar=False) == {"reach-v3": 0}
    assert collect(["reach-v3"], a, num_demos=6, workers=2, progress_bar=False) == {"reach-v3": 3}
    collect(["reach-v3"], b, num_demos=6, workers=2, progress_bar=False)
    for x, y, z in zip(*(read_task_file(task_file(d, "reach-v3"))[0] for d in (a, b, small_data))):
        assert x.seed == y.seed == z.seed
        assert np.array_equal(x.obs, y.obs) and np.array_equal(x.actions, z.actions)


def test_sigkill_midway_then_resume_matches_uninterrupted(tmp_path, small_data):
    out = tmp_path / "killed"
    cmd = [
        sys.executable,
        "-m",
        "demoformer.cli",
        "collect",
        "--tasks",
        "reach,push-v3",
        "--num-demos",
        "6",
        "--out",
        str(out),
        "--workers",
        "2",
    ]
    proc = subprocess.Popen(cmd, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 120
    while not list(out.glob("*.hdf5")) and time.time() < deadline and proc.poll() is None:
        time.sleep(0.05)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    for path in out.glob("*.hdf5"):  # whatever is there is complete and readable
        read_task_file(path)
    collect(["reach-v3", "push-v3"], out, num_demos=6, workers=2, progress_bar=False)
    for task in ("reach-v3", "push-v3"):
        got = read_task_file(task_file(out, task))[0]
        want = read_task_file(task_file(small_data, task))[0]
        assert [d.seed for d in got] == [d.seed for d in want]
        assert all(np.array_equal(g.obs, w.obs) for g, w in zip(got, want))
