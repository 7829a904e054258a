"""Handing freed memory back to the operating system after reading many small HDF5 objects.

Reading a task file of 5,000 demonstrations opens 15,000 HDF5 objects. Once the file is closed,
HDF5 keeps their freed headers on its own free lists and glibc keeps the small freed blocks,
which together stay resident at about the size of the arrays read (measured by
``benchmarks/data_path.py``). ``release_freed_memory`` empties both, where the platform has
them (Linux with glibc); elsewhere it does nothing.
"""

from __future__ import annotations

import ctypes
import ctypes.util
from functools import cache
from pathlib import Path


@cache
def _hdf5_library() -> ctypes.CDLL | None:
    """The HDF5 library h5py runs on (the copy already loaded in this process), if found."""
    import h5py  # noqa: F401  (loads the library whose file is looked up below)

    maps = Path("/proc/self/maps")
    if not maps.exists():
        return None
    for line in maps.read_text().splitlines():
        name = Path(line.split()[-1]).name if line.split() else ""
        if name.startswith("libhdf5") and "_hl" not in name and ".so" in name:
            return ctypes.CDLL(line.split()[-1])
    return None


@cache
def _libc() -> ctypes.CDLL | None:
    """glibc, whose ``malloc_trim`` returns freed heap pages; None on other C libraries."""
    name = ctypes.util.find_library("c")
    try:
        libc = ctypes.CDLL(name) if name else None
    except OSError:
        return None
    return libc if libc is not None and hasattr(libc, "malloc_trim") else None


def release_freed_memory() -> None:
    """Empty HDF5's free lists and return freed heap pages to the system (no-op where the
    platform lacks either): what a large read leaves behind stops counting as resident."""
    hdf5, libc = _hdf5_library(), _libc()
    if hdf5 is not None and hasattr(hdf5, "H5garbage_collect"):
        hdf5.H5garbage_collect()
    if libc is not None:
        libc.malloc_trim(0)
