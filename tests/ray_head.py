"""A local Ray instance that the tests of one session share (``tests/conftest.py``,
``ray_address``): ``python ray_head.py FOLDER`` starts it with one CPU, writes its address to
``FOLDER/address`` once it takes tasks, and shuts it down once every process whose pid is listed
in ``FOLDER/users`` (its starter's first) has ended, and removes the folder."""

from __future__ import annotations

import os
import shutil
import sys
import time
from pathlib import Path

import ray


def alive(pid: int) -> bool:
    """Whether process ``pid`` still runs."""
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    return True


def main(folder: Path) -> None:
    ray.init(num_cpus=1, include_dashboard=False, log_to_driver=False)
    address = ray.get_runtime_context().gcs_address
    (folder / "address.tmp").write_text(address)
    os.replace(folder / "address.tmp", folder / "address")
    users = folder / "users"
    while any(alive(int(pid)) for pid in users.read_text().split()):
        time.sleep(0.5)
    ray.shutdown()
    shutil.rmtree(folder, ignore_errors=True)


if __name__ == "__main__":
    main(Path(sys.argv[1]))
