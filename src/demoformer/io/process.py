"""Worker processes that do not outlive the run that started them."""

from __future__ import annotations

import ctypes
import multiprocessing
import multiprocessing.connection
import os
import signal
import sys
import threading

PR_SET_PDEATHSIG = 1
"""Linux ``prctl`` option: the signal a process gets when its parent dies."""


def die_with_parent() -> None:
    """End this worker as soon as the run that started it dies, so that a run killed on its own
    pid leaves no worker computing, and writing into its folders, beside the run that resumes it
    (a worker ended so is a killed unit: it resumes). A thread waits for the run's end on
    multiprocessing's parent sentinel, which also serves workers forked from a server process;
    on Linux the kernel SIGKILLs a worker whose parent process dies, too."""
    if sys.platform.startswith("linux"):
        try:
            ctypes.CDLL(None, use_errno=True).prctl(PR_SET_PDEATHSIG, int(signal.SIGKILL), 0, 0, 0)
        except (OSError, AttributeError):
            pass
    parent = multiprocessing.parent_process()
    if parent is not None:
        threading.Thread(target=_exit_when_ended, args=(parent,), daemon=True).start()


def _exit_when_ended(parent: multiprocessing.process.BaseProcess) -> None:
    """Wait until ``parent`` has ended (at once if it already has), then end this process."""
    multiprocessing.connection.wait([parent.sentinel])
    os._exit(1)


def worker_context(preload: list[str]) -> multiprocessing.context.BaseContext:
    """The start method of worker pools: where the platform has one, workers fork from a server
    process that has imported ``preload`` once (torch and Meta-World take seconds a process;
    a process's first pool starts the server, and later pools share it); else spawn."""
    if "forkserver" not in multiprocessing.get_all_start_methods():
        return multiprocessing.get_context("spawn")
    context = multiprocessing.get_context("forkserver")
    context.set_forkserver_preload(preload)
    return context
