"""Named tensors in safetensors files, written atomically; loading never unpickles."""

from __future__ import annotations

import json
from pathlib import Path

import safetensors
import safetensors.torch
import torch

from demoformer.errors import UserError
from demoformer.io.atomic import write_bytes_atomic


def save_tensors_atomic(
    path: Path, tensors: dict[str, torch.Tensor], metadata: dict[str, str] | None = None
) -> None:
    """Atomically save named tensors (copied to contiguous CPU tensors) as a safetensors file,
    the same bytes for the same tensors and metadata in every process."""
    cpu = {name: t.detach().to("cpu").contiguous() for name, t in tensors.items()}
    write_bytes_atomic(Path(path), sorted_metadata(safetensors.torch.save(cpu, metadata=metadata)))


def sorted_metadata(blob: bytes) -> bytes:
    """The safetensors file ``blob`` with its metadata keys in sorted order. safetensors writes
    them in hash order, which changes from process to process, so equal weights would give
    unequal files; the header keeps its length (same keys and values, compact JSON)."""
    size = int.from_bytes(blob[:8], "little")
    header = json.loads(blob[8 : 8 + size])
    if not header.get("__metadata__"):
        return blob
    header["__metadata__"] = dict(sorted(header["__metadata__"].items()))
    text = json.dumps(header, separators=(",", ":"), ensure_ascii=False).encode()
    if len(text) > size:  # not the compact JSON safetensors writes: leave it as it is
        return blob
    return blob[:8] + text.ljust(size) + blob[8 + size :]


def _open_error(path: Path, exc: Exception) -> UserError:
    detail = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return UserError(f"{path}: not a readable safetensors file ({detail})")


def load_tensors(path: Path) -> dict[str, torch.Tensor]:
    """The named CPU tensors of a safetensors file; ``UserError`` if missing or not safetensors."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: file not found")
    try:
        return safetensors.torch.load_file(path, device="cpu")
    except Exception as exc:
        raise _open_error(path, exc) from exc


def read_tensor_metadata(path: Path) -> dict[str, str]:
    """The string metadata of a safetensors file (empty if none); ``UserError`` if unreadable."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: file not found")
    try:
        with safetensors.safe_open(path, framework="pt") as f:
            return dict(f.metadata() or {})
    except Exception as exc:
        raise _open_error(path, exc) from exc
