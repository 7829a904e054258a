"""Worker processes end with the run that started them: a run killed on its own pid (not its
process group) leaves no worker computing beside the run that resumes it."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

RUN = """
import time
from demoformer.backends import Unit, run_units
run_units([Unit(f"unit{i}", time.sleep, (120,)) for i in range(2)], "local", 2)
"""


def children(pid: int) -> set[int]:
    """The pids of ``pid``'s child processes, from /proc."""
    found = set()
    for task in Path(f"/proc/{pid}/task").iterdir():
        found |= {int(c) for c in (task / "children").read_text().split()}
    return found


def alive(pid: int) -> bool:
    """Whether ``pid`` is a process that has not yet exited (a zombie counts as exited)."""
    try:
        return Path(f"/proc/{pid}/stat").read_text().split(") ")[-1][0] != "Z"
    except FileNotFoundError:
        return False


@pytest.mark.skipif(not Path("/proc/self/task").is_dir(), reason="needs Linux's /proc")
def test_local_workers_die_when_the_run_is_killed_on_its_own_pid():
    run = subprocess.Popen([sys.executable, "-c", RUN], stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    workers: set[int] = set()
    while time.monotonic() < deadline and run.poll() is None:
        # the two pool workers once the units run: children of the run's fork server
        servers = {p for p in children(run.pid) if "forkserver" in _cmdline(p)}
        workers = {w for server in servers for w in children(server)}
        if len(workers) == 2:
            break
        time.sleep(0.05)
    assert len(workers) == 2, "the pool's workers never started"
    os.kill(run.pid, signal.SIGKILL)
    run.wait()
    while time.monotonic() < deadline and any(alive(p) for p in workers):
        time.sleep(0.05)
    assert not any(alive(p) for p in workers), "a worker outlived the killed run"


def _cmdline(pid: int) -> str:
    try:
        return Path(f"/proc/{pid}/cmdline").read_bytes().replace(b"\0", b" ").decode()
    except FileNotFoundError:
        return ""
