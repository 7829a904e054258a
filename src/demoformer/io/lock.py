"""One writer per output folder: an advisory lock (``fcntl.flock``) on ``FOLDER/.demoformer.lock``
held by ``collect``, ``train`` and ``reproduce`` while they write there. A second process waits,
saying which process it waits for; the kernel drops the lock when its holder dies, so a killed
run never blocks the next one."""

from __future__ import annotations

import fcntl
import os
import sys
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from demoformer.io.atomic import check_output_dir

LOCK_NAME = ".demoformer.lock"
_HELD: dict[Path, int] = {}
"""Folders this process holds, with how many nested holds (a reproduction's collection may lock
the folder that it already holds)."""


def _open_locked(path: Path, blocking: bool) -> int | None:
    """An open descriptor of ``path`` holding its lock, or None if another process holds it
    (only when not ``blocking``). Retries when the file was replaced while we waited."""
    while True:
        path.parent.mkdir(parents=True, exist_ok=True)
        fd = os.open(path, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | (0 if blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            os.close(fd)
            return None
        try:
            same = os.fstat(fd).st_ino == os.stat(path).st_ino
        except FileNotFoundError:
            same = False
        if same:
            return fd
        os.close(fd)


def lock_holder(folder: Path | str) -> str | None:
    """Who holds ``folder``'s lock (``pid N (command)``), or None when it is free."""
    path = Path(folder) / LOCK_NAME
    if not path.exists():
        return None
    fd = _open_locked(path, blocking=False)
    if fd is not None:
        os.close(fd)
        return None
    return path.read_text().strip() or "another process"


@contextmanager
def folder_lock(folder: Path | str, command: str) -> Iterator[None]:
    """Hold ``folder``'s lock (creating the folder) while the block runs; if another process
    holds it, say so on stderr and wait for it to finish. A folder that this call created and
    that holds nothing but the lock when the block ends (a refused input) is removed again."""
    folder = Path(folder)
    created = not folder.exists()
    check_output_dir(folder)
    key = folder.resolve()
    if key in _HELD:
        _HELD[key] += 1
        try:
            yield
        finally:
            _HELD[key] -= 1
        return
    path = folder / LOCK_NAME
    fd = _open_locked(path, blocking=False)
    if fd is None:
        holder = lock_holder(folder) or "another process"
        print(f"demoformer: {folder} is in use by {holder}; waiting for it to finish",
              file=sys.stderr, flush=True)  # fmt: skip
        fd = _open_locked(path, blocking=True)
    _describe(fd, f"pid {os.getpid()} ({command})\n")
    _HELD[key] = 1
    try:
        yield
    finally:
        del _HELD[key]
        if created and [p.name for p in folder.iterdir()] == [LOCK_NAME]:
            path.unlink()
            folder.rmdir()
        else:
            _describe(fd, "")
        os.close(fd)


def _describe(fd: int, holder: str) -> None:
    """Write who holds the lock into the lock file: information only, so a full disk that
    refuses it is no error here (the holder's own writes report it)."""
    try:
        os.ftruncate(fd, 0)
        os.pwrite(fd, holder.encode(), 0)
    except OSError:
        pass
