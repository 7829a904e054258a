"""Named tensors in safetensors files, written atomically; loading never unpickles."""

from __future__ import annotations

from pathlib import Path

import safetensors
import safetensors.torch
import torch

from demoformer.errors import UserError
from demoformer.io.atomic import write_bytes_atomic


def save_tensors_atomic(
    path: Path, tensors: dict[str, torch.Tensor], metadata: dict[str, str] | None = None
) -> None:
    """Atomically save named tensors (copied to contiguous CPU tensors) as a safetensors file."""
    cpu = {name: t.detach().to("cpu").contiguous() for name, t in tensors.items()}
    write_bytes_atomic(Path(path), safetensors.torch.save(cpu, metadata=metadata))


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
