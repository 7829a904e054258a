"""Atomic files: a writer writes to a temporary name unique to it (process id and a random
token) beside the target, the bytes are flushed to disk, then the file is renamed over the
target; a crash never leaves a half file under the target's name. ``atomic_path`` serves any
writer that takes a path (h5py, imageio); the JSON helpers use it too. A write that fails because
the disk is full becomes ``DiskFullError``, a one-line ``UserError``."""

from __future__ import annotations

import errno
import json
import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from demoformer.errors import UserError

TMP_MARK = ".tmp"
FULL_ERRNOS = (errno.ENOSPC, errno.EDQUOT)
FULL_TEXTS = ("no space left on device", "disk quota exceeded", "os error 28", "errno = 28")


class DiskFullError(UserError):
    """A file could not be written because its file system is full (or over quota)."""

    def __init__(self, path: Path | str):
        self.path = str(path)
        super().__init__(
            f"{path}: disk full (no space left on device); free some space and run the same"
            " command again: it resumes from what was saved"
        )

    def __reduce__(self):
        return DiskFullError, (self.path,)


def is_disk_full(err: BaseException) -> bool:
    """Whether ``err`` (or an error it was raised from) says that the disk is full, by its
    errno or by its text (h5py, safetensors and ffmpeg report it in their messages)."""
    seen: BaseException | None = err
    while seen is not None:
        if isinstance(seen, OSError) and seen.errno in FULL_ERRNOS:
            return True
        if any(text in str(seen).lower() for text in FULL_TEXTS):
            return True
        seen = seen.__cause__ or seen.__context__
    return False


def free_bytes(folder: Path) -> int:
    """Bytes this process may still write on the file system of ``folder`` (root may use the
    blocks reserved for it)."""
    st = os.statvfs(folder)
    return (st.f_bfree if os.geteuid() == 0 else st.f_bavail) * st.f_frsize


def temp_name(path: Path, keep_suffix: bool = False) -> Path:
    """A hidden temporary name beside ``path``, unique to this writer: ``.NAME.PID-TOKEN.tmp``,
    or with ``keep_suffix`` ``.STEM.PID-TOKEN.tmp.SUFFIX`` (for writers that choose a format
    by suffix, such as imageio)."""
    token = f"{os.getpid()}-{secrets.token_hex(4)}"
    if keep_suffix:
        return path.with_name(f".{path.stem}.{token}{TMP_MARK}{path.suffix}")
    return path.with_name(f".{path.name}.{token}{TMP_MARK}")


def _fsync(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


@contextmanager
def atomic_path(path: Path | str, keep_suffix: bool = False) -> Iterator[Path]:
    """Yield a temporary path to write ``path``'s content to; when the block ends without an
    error, the file is flushed to disk and renamed to ``path``; on an error it is removed, and
    an error of a full disk is raised as ``DiskFullError``. A writer that hides its errors (the
    ffmpeg of imageio) cannot pass off a file cut short by a full disk: the file is refused if
    the disk has no byte left once it is written."""
    path = Path(path)
    tmp = temp_name(path, keep_suffix)
    try:
        yield tmp
        _fsync(tmp)
        if free_bytes(tmp.parent) == 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC), str(path))
        os.replace(tmp, path)
    except BaseException as err:
        full = isinstance(err, Exception) and is_disk_full(err)
        tmp.unlink(missing_ok=True)
        if full and not isinstance(err, DiskFullError):
            raise DiskFullError(path) from err
        raise


def remove_stale_temporaries(folder: Path, pattern: str = "*") -> None:
    """Delete the temporary files of targets matching ``pattern`` that killed writers left in
    ``folder`` (never a complete file: those were renamed)."""
    for stale in Path(folder).glob(f".{pattern}.*{TMP_MARK}"):
        stale.unlink(missing_ok=True)


def write_bytes_atomic(path: Path | str, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_json(path: Path | str, document: dict) -> None:
    """Write ``document`` as indented JSON, atomically."""
    write_bytes_atomic(path, (json.dumps(document, indent=2, sort_keys=True) + "\n").encode())


def read_json(path: Path | str) -> dict:
    """A JSON file, or a one-line error naming it."""
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise UserError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise UserError(f"{path}: not readable JSON ({err})") from None


def check_output_dir(out: Path) -> None:
    """Create the folder ``out``, or refuse a path that is a file or cannot be written."""
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise UserError(f"{out}: output path exists and is not a folder")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"{out}: cannot create output folder ({err.strerror})") from None
    if not os.access(out, os.W_OK | os.X_OK):
        raise UserError(f"{out}: output folder is not writable")
