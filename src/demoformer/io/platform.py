"""What a run records and runs on: the package versions (provenance) and the torch device.
Torch is imported only to resolve a device, so that what records provenance (the data store,
the study scripts) does not pay for importing it."""

from __future__ import annotations

from functools import cache
from importlib import metadata
from typing import TYPE_CHECKING

from demoformer.errors import UserError

if TYPE_CHECKING:
    import torch

PROVENANCE_PACKAGES = ("demoformer", "metaworld", "mujoco", "torch", "numpy", "h5py")


def package_versions() -> dict[str, str | None]:
    """Installed versions of the packages that decide whether a result reproduces (read once a
    process: each lookup scans the installed distributions, and every checkpoint records them)."""
    return dict(_installed_versions())


@cache
def _installed_versions() -> tuple[tuple[str, str | None], ...]:
    def version(name: str) -> str | None:
        try:
            return metadata.version(name)
        except metadata.PackageNotFoundError:
            return None

    return tuple((name, version(name)) for name in PROVENANCE_PACKAGES)


def resolve_device(name: str) -> torch.device:
    """``auto`` is CUDA when available, else the CPU; an unavailable CUDA is a clear error."""
    import torch

    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise UserError("--device cuda asked for, but no CUDA device is available")
    if name != "cpu" and not name.startswith("cuda"):
        raise UserError(f"unknown device {name!r}; use cpu, cuda or auto")
    return torch.device(name)
