"""The smoke reproduction that the reproduction tests compare with, built once a session."""

from __future__ import annotations

import pytest

from demoformer.reproduce.run import reproduce

from .smoke_runs import data_copy, smoke


@pytest.fixture(scope="session")
def local_run(small_data, built_once):
    """The smoke reproduction on one worker, so its units run in this process; once a session
    (``built_once``: the pytest-xdist workers share it). Its output folder, and a copy of the
    data it read."""

    def build(tmp):
        reproduce(tmp / "out", smoke(data_copy(small_data, tmp), workers=1), "smoke")

    tmp, _ = built_once("local-run", build)
    return tmp / "out", tmp / "data"
