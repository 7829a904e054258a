"""The smoke reproduction that the reproduction tests compare with, built once a session."""

from __future__ import annotations

import pytest

from demoformer import backends
from demoformer.reproduce.run import reproduce

from .smoke_runs import InProcess, data_copy, smoke


@pytest.fixture(scope="session")
def local_run(small_data, built_once):
    """The smoke reproduction, its units run in this process (``InProcess``); once a session
    (``built_once``: the pytest-xdist workers share it). Its output folder, and a copy of the
    data it read."""

    def build(tmp):
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(backends, "_executor", InProcess)
            reproduce(tmp / "out", smoke(data_copy(small_data, tmp)), "smoke")

    tmp, _ = built_once("local-run", build)
    return tmp / "out", tmp / "data"
