"""Shared fixtures: small real datasets collected once per test session."""

from __future__ import annotations

import os

import pytest

os.environ.setdefault("MUJOCO_GL", "osmesa")


@pytest.fixture(scope="session")
def small_data(tmp_path_factory):
    """Six scripted demonstrations each of three quick tasks (real Meta-World episodes)."""
    from demoformer.collect import collect

    out = tmp_path_factory.mktemp("data")
    collect(["reach-v3", "button-press-v3", "push-v3"], 6, out, workers=2, progress_bar=False)
    return out
