"""Atomic files: a writer writes to a temporary name unique to it (process id and a random
token) beside the target, the bytes are flushed to disk, then the file is renamed over the
target; a crash never leaves a half file under the target's name. ``atomic_path`` serves any
writer that takes a path (h5py, imageio); the JSON helpers use it too."""

from __future__ import annotations

import json
import os
import secrets
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from demoformer.errors import UserError

TMP_MARK = ".tmp"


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
    error, the file is flushed to disk and renamed to ``path``; on an error it is removed."""
    path = Path(path)
    tmp = temp_name(path, keep_suffix)
    try:
        yield tmp
        _fsync(tmp)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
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
