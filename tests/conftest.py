"""Shared fixtures: small real datasets collected once per test session; one torch thread in
this process and in the processes it starts; and the ``sim`` marker's guard: a test that steps
MuJoCo (or uses a simulated dataset) must carry ``@pytest.mark.sim``, so that
``pytest -m "not sim"`` stays a fast subset."""

from __future__ import annotations

import gc
import importlib.util
import json
import os
import runpy
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest

os.environ.setdefault("MUJOCO_GL", "osmesa")
# The tests' tensors are tiny: on a small or busy machine more torch threads only wait for each
# other (one test ran 17x slower with two threads on two shared cores). Subprocesses inherit it.
os.environ.setdefault("OMP_NUM_THREADS", "1")

SMALL_TASKS = [
    "reach-v3",
    "button-press-v3",
    "push-v3",
    "door-unlock-v3",
    "pick-place-v3",
    "box-close-v3",
    "hammer-v3",
    "stick-push-v3",
]
SIMULATED_FIXTURES = {"small_data"}


def pytest_collection_modifyitems(items) -> None:
    """Refuse a test that uses a simulated dataset without the ``sim`` marker."""
    for item in items:
        uses = SIMULATED_FIXTURES & set(getattr(item, "fixturenames", ()))
        if uses and item.get_closest_marker("sim") is None:
            raise pytest.UsageError(f"{item.nodeid} uses {', '.join(uses)}: mark it sim")


@pytest.fixture(scope="session", autouse=True)
def _one_torch_thread():
    """One torch thread in this process too (in case torch was imported before this file)."""
    import torch

    torch.set_num_threads(1)


@pytest.fixture(autouse=True)
def _no_simulation_unless_marked(request, monkeypatch):
    """In a test without the ``sim`` marker, stepping MuJoCo is an error. (MuJoCo is imported
    by the first test, not by this file: pytest-xdist's controller process runs no test.)"""
    if request.node.get_closest_marker("sim") is None:

        def refuse(*args, **kwargs):
            raise RuntimeError(f"{request.node.nodeid} steps MuJoCo: mark it @pytest.mark.sim")

        monkeypatch.setattr("mujoco.mj_step", refuse)


def session_folder(tmp_path_factory, name: str) -> Path:
    """A folder for this test session: under pytest-xdist, one folder that all its workers share
    (their base temporary folders' parent), so that what one worker built the others reuse."""
    if os.environ.get("PYTEST_XDIST_WORKER") is None:
        return tmp_path_factory.mktemp(name)
    return tmp_path_factory.getbasetemp().parent / name


def build_once(tmp_path_factory, name: str, build: Callable[[Path], Any]) -> tuple[Path, Any]:
    """``build(folder)`` once a test session into the ``session_folder`` ``name``; returns the
    folder and what ``build`` returned (JSON, kept beside the folder). A second pytest-xdist
    worker waits on the folder's lock, then finds it complete and reads what it returned. For
    fixtures that tests only read."""
    from demoformer.io.lock import folder_lock

    out = session_folder(tmp_path_factory, name)
    done = out.parent / f"{out.name}.complete"
    with folder_lock(out, "tests"):
        if not done.exists():
            done.write_text(json.dumps(build(out)))
    return out, json.loads(done.read_text())


@pytest.fixture(scope="session")
def small_data(tmp_path_factory):
    """Six scripted demonstrations each of a few quick tasks (real Meta-World episodes): three
    reach-to-pick-place train tasks, its three validation tasks, one of its test tasks, and push.
    Collected once a session (``build_once``)."""
    from demoformer.data.collect import collect

    def build(out: Path) -> None:
        collect(SMALL_TASKS, out, num_demos=6, workers=2, progress_bar=False)

    return build_once(tmp_path_factory, "data", build)[0]


def ray_folder() -> Path:
    """The folder of this test session's shared Ray instance (one for all pytest-xdist
    workers of a run)."""
    run = os.environ.get("PYTEST_XDIST_TESTRUNUID") or f"pid{os.getpid()}"
    return Path(tempfile.gettempdir()) / f"demoformer-tests-ray-{run}"


def start_ray_head() -> Path:
    """Start the session's Ray instance (``tests/ray_head.py``) in the background, unless a
    process of this session already has; returns its folder."""
    folder = ray_folder()
    try:
        folder.mkdir(parents=True)  # exclusive: the session's first process starts it
    except FileExistsError:
        return folder
    with open(folder / "users", "a") as users:
        users.write(f"{os.getpid()}\n")
    with open(folder / "log", "w") as log:
        script = Path(__file__).with_name("ray_head.py")
        subprocess.Popen([sys.executable, str(script), str(folder)], stdin=subprocess.DEVNULL,
                         stdout=log, stderr=subprocess.STDOUT, start_new_session=True)  # fmt: skip
    return folder


def pytest_collection_finish(session) -> None:
    """Start the Ray instance as soon as a selected test needs it (``ray_address``), so that its
    start-up, seconds of daemon processes, overlaps the tests that run before; and move what
    collection imported (torch, Meta-World: millions of objects that live to the end) out of
    the garbage collector's sight (``gc.freeze``), so that its full collections during the
    tests walk only what the tests create."""
    needed = any("ray_address" in getattr(item, "fixturenames", ()) for item in session.items)
    if needed and importlib.util.find_spec("ray") is not None:
        start_ray_head()
    gc.freeze()


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config) -> None:
    """Freeze every object before the interpreter ends: its last collections would otherwise
    walk all that torch created, for a second in each pytest-xdist worker, which the run waits
    for; the operating system frees the memory either way."""
    gc.freeze()


@pytest.fixture(scope="session")
def ray_address() -> str:
    """The address of a one-CPU Ray instance that all processes of the test session share:
    the tests that run units on Ray connect to it (``parallel.address``) rather than each
    starting a local instance (4 s of daemons here, and two side by side on 2 busy cores took
    twice as long); its tasks run one at a time. It ends when its users have."""
    pytest.importorskip("ray")
    folder = start_ray_head()
    with open(folder / "users", "a") as users:
        users.write(f"{os.getpid()}\n")
    address, deadline = folder / "address", time.monotonic() + 120
    while not address.exists():
        if time.monotonic() > deadline:
            pytest.fail(f"the tests' Ray instance did not start: see {folder / 'log'}")
        time.sleep(0.05)
    return address.read_text()


@pytest.fixture(scope="session")
def built_once(tmp_path_factory) -> Callable[[str, Callable[[Path], Any]], tuple[Path, Any]]:
    """``built_once(name, build)``: ``build_once`` for session-scoped fixtures of test files."""
    return lambda name, build: build_once(tmp_path_factory, name, build)


@pytest.fixture
def run_as_script(capsys, monkeypatch) -> Callable[..., tuple[int, str, str]]:
    """``run(script, *args)`` runs a script file as ``python script args...`` does (as
    ``__main__``, with that ``sys.argv``) but in this process, sparing an interpreter's start and
    imports; returns its exit status, stdout and stderr. A test of what a failing script's
    process prints runs it in a process of its own."""

    def run(script: Path, *args: str) -> tuple[int, str, str]:
        monkeypatch.setattr(sys, "argv", [str(script), *args])
        capsys.readouterr()
        try:
            runpy.run_path(str(script), run_name="__main__")
            code = 0
        except SystemExit as end:
            code = end.code if isinstance(end.code, int) else int(end.code is not None)
        out, err = capsys.readouterr()
        return code, out, err

    return run


class Forked:
    """``target()`` in a child process forked from this test process, in a session of its own:
    a process to kill or to make wait, without an interpreter's start and the imports of torch
    and Meta-World (seconds each time). Its exit status is what ``target`` returns (0 for None).
    With ``capture``, its stdout and stderr come back through pipes (``stdout``, ``stderr``:
    files to read as it writes); else they, like its stdin, are ``/dev/null``."""

    def __init__(self, target: Callable[[], int | None], capture: bool = False):
        pipes = [os.pipe() for _ in range(2)] if capture else []
        self.pid = os.fork()
        if self.pid == 0:
            for read, _ in pipes:
                os.close(read)
            self._child(target, [write for _, write in pipes])
        for _, write in pipes:
            os.close(write)
        self.stdout, self.stderr = (os.fdopen(read) for read, _ in pipes) if capture else (
            None, None)  # fmt: skip
        self.returncode: int | None = None

    @staticmethod
    def _child(target: Callable[[], int | None], outputs: list[int]) -> None:
        """Run ``target`` with the standard streams moved off the test process's own (the
        pytest-xdist channel among them), and end without the parent's exit handlers."""
        code = 1
        try:
            os.setsid()
            devnull = os.open(os.devnull, os.O_RDWR)
            for fd, stream in zip((0, 1, 2), (devnull, *(outputs or (devnull, devnull)))):
                os.dup2(stream, fd)
            sys.stdin = open(0, closefd=False)
            sys.stdout = open(1, "w", buffering=1, closefd=False)
            sys.stderr = open(2, "w", buffering=1, closefd=False)
            code = target() or 0
        except BaseException:
            import traceback

            traceback.print_exc()
        finally:
            sys.stdout.flush()
            sys.stderr.flush()
            os._exit(code)

    def poll(self) -> int | None:
        """Its exit status once it has ended, else None."""
        if self.returncode is None:
            pid, status = os.waitpid(self.pid, os.WNOHANG)
            if pid:
                self.returncode = os.waitstatus_to_exitcode(status)
        return self.returncode

    def wait(self) -> int:
        """Wait for it to end; its exit status."""
        if self.returncode is None:
            self.returncode = os.waitstatus_to_exitcode(os.waitpid(self.pid, 0)[1])
        return self.returncode

    def kill_when(self, ready: Callable[[], Any], timeout: float = 120) -> None:
        """``kill`` it as soon as ``ready()`` holds (or once it has ended by itself, or after
        ``timeout`` seconds): polls for the state, no fixed wait."""
        deadline = time.monotonic() + timeout
        while not ready() and self.poll() is None and time.monotonic() < deadline:
            time.sleep(0.005)
        self.kill()

    def kill(self) -> None:
        """SIGKILL it and every process of its session (its workers), and reap it."""
        if self.returncode is None:
            try:
                os.killpg(self.pid, signal.SIGKILL)
            except ProcessLookupError:
                pass
            self.wait()


@pytest.fixture
def forked() -> Iterator[Callable[..., Forked]]:
    """``start(target, capture=False)``: a ``Forked`` child running ``target()``; any still
    running at the test's end is killed."""
    started: list[Forked] = []

    def start(target: Callable[[], int | None], capture: bool = False) -> Forked:
        started.append(Forked(target, capture))
        return started[-1]

    yield start
    for child in started:
        child.kill()
        for stream in (child.stdout, child.stderr):
            if stream is not None:
                stream.close()


@pytest.fixture
def forked_command(forked) -> Callable[..., Forked]:
    """``start(*argv, capture=False)``: ``demoformer ARGV`` in a ``Forked`` child."""

    def start(*argv: Any, capture: bool = False) -> Forked:
        from demoformer.cli import main

        return forked(lambda: main([str(a) for a in argv]), capture)

    return start
