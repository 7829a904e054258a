"""Shared fixtures: small real datasets collected once per test session."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "osmesa")

SMALL_TASKS = [
    "reach-v3",
    "button-press-v3",
    "push-v3",
    "button-press-wall-v3",
    "door-unlock-v3",
    "pick-place-v3",
]


@pytest.fixture(scope="session")
def small_data(tmp_path_factory):
    """Six scripted demonstrations each of a few quick tasks (real Meta-World episodes): two
    reach-to-pick-place train tasks, its two validation tasks, one of its test tasks, and push."""
    from demoformer.collect import collect

    out = tmp_path_factory.mktemp("data")
    collect(SMALL_TASKS, 6, out, workers=2, progress_bar=False)
    return out
