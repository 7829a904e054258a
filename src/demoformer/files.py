"""Small file helpers shared by every stage: atomic writes (a crash never leaves a half file),
JSON documents, and the package versions recorded for provenance. No torch import here."""

from __future__ import annotations

import json
import os
import secrets
from importlib import metadata
from pathlib import Path

from demoformer.errors import UserError

PROVENANCE_PACKAGES = ("demoformer", "metaworld", "mujoco", "torch", "numpy", "h5py")


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to a temporary file next to ``path``, flush it to disk, then rename it."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{secrets.token_hex(4)}.tmp")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o666)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_json(path: Path, document: dict) -> None:
    """Write ``document`` as indented JSON, atomically."""
    write_bytes_atomic(Path(path), (json.dumps(document, indent=2, sort_keys=True) + "\n").encode())


def read_json(path: Path) -> dict:
    """A JSON file, or a one-line error naming it."""
    try:
        return json.loads(Path(path).read_text())
    except FileNotFoundError:
        raise UserError(f"{path}: file not found") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise UserError(f"{path}: not readable JSON ({err})") from None


def package_versions() -> dict[str, str | None]:
    """Installed versions of the packages that decide whether a result reproduces."""
    versions: dict[str, str | None] = {}
    for name in PROVENANCE_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions
