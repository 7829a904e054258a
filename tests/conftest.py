"""Shared fixtures: small real datasets collected once per test session; one torch thread in
this process and in the processes it starts; and the ``sim`` marker's guard: a test that steps
MuJoCo (or uses a simulated dataset) must carry ``@pytest.mark.sim``, so that
``pytest -m "not sim"`` stays a fast subset."""

from __future__ import annotations

import json
import os
import runpy
import sys
from collections.abc import Callable
from pathlib import Path
from typing import Any

import mujoco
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
    """In a test without the ``sim`` marker, stepping MuJoCo is an error."""
    if request.node.get_closest_marker("sim") is None:

        def refuse(*args, **kwargs):
            raise RuntimeError(f"{request.node.nodeid} steps MuJoCo: mark it @pytest.mark.sim")

        monkeypatch.setattr(mujoco, "mj_step", refuse)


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


@pytest.fixture
def one_ray_at_a_time(tmp_path_factory):
    """Holds a lock that all pytest-xdist workers share while the test runs, so that no two
    tests start a local Ray instance at once: each starts a handful of daemon processes; side by
    side on 2 busy cores the two Ray tests took 39 and 47 s, one after the other 22 and 37 s."""
    from demoformer.io.lock import folder_lock

    with folder_lock(session_folder(tmp_path_factory, "ray-lock"), "tests"):
        yield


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
