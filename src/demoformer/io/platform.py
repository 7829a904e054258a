"""What a run records and runs on: the package versions (provenance) and the torch device."""

from __future__ import annotations

from importlib import metadata

import torch

from demoformer.errors import UserError

PROVENANCE_PACKAGES = ("demoformer", "metaworld", "mujoco", "torch", "numpy", "h5py")


def package_versions() -> dict[str, str | None]:
    """Installed versions of the packages that decide whether a result reproduces."""
    versions: dict[str, str | None] = {}
    for name in PROVENANCE_PACKAGES:
        try:
            versions[name] = metadata.version(name)
        except metadata.PackageNotFoundError:
            versions[name] = None
    return versions


def resolve_device(name: str) -> torch.device:
    """``auto`` is CUDA when available, else the CPU; an unavailable CUDA is a clear error."""
    if name == "auto":
        name = "cuda" if torch.cuda.is_available() else "cpu"
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise UserError("--device cuda asked for, but no CUDA device is available")
    if name != "cpu" and not name.startswith("cuda"):
        raise UserError(f"unknown device {name!r}; use cpu, cuda or auto")
    return torch.device(name)
