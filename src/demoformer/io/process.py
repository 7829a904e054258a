"""Worker processes that do not outlive the run that started them."""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys

PR_SET_PDEATHSIG = 1
"""Linux ``prctl`` option: the signal a process gets when its parent dies."""


def die_with_parent() -> None:
    """Have the kernel SIGKILL this worker when its parent process dies (Linux; elsewhere a
    no-op), so that a run killed on its own pid leaves no worker computing, and writing into its
    folders, beside the run that resumes it. A worker killed so is a killed unit: it resumes."""
    if not sys.platform.startswith("linux"):
        return
    try:
        ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
    except (OSError, AttributeError):
        return
    parent = multiprocessing.parent_process()
    if parent is not None and not parent.is_alive():  # it died before the signal was asked for
        os._exit(1)
