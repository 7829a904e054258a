"""What starting the local workers costs: the smoke reproduction's units (3 pre-trainings, 12
cells; its data collected first, outside the measure) run by

* ``spawn``: a pool of 2 workers, each a fresh interpreter that imports torch and Meta-World
  (the local backend before);
* ``forkserver``: a pool of 2 workers forked from a server process that has imported the units'
  modules once (``io.process.worker_context``, the local backend now);
* ``in_process``: one worker, the units run in the main process (``--workers 1`` now).

Each arm runs in a fresh process, ``--repeats`` times in turn. Prints one JSON line last: the
median wall seconds of each arm and the ratios spawn / forkserver and spawn / in_process.
``.venv/bin/python benchmarks/workers.py [--repeats 3]``
"""

from __future__ import annotations

import argparse
import json
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ARM = """
import multiprocessing, sys, time
from demoformer import backends
from demoformer.reproduce.profiles import build_config
from demoformer.reproduce.run import reproduce
arm, data, out = sys.argv[1:4]
if arm == "spawn":
    backends.worker_context = lambda modules: multiprocessing.get_context("spawn")
workers = 1 if arm == "in_process" else 2
config = build_config("smoke", {"grid.data": data}, {"parallel.workers": workers})
start = time.perf_counter()
reproduce(out, config, "smoke")
print(time.perf_counter() - start)
"""


def run_arm(arm: str, data: Path, out: Path) -> float:
    """Wall seconds of the smoke reproduction's units by ``arm``, in a fresh process."""
    done = subprocess.run([sys.executable, "-c", ARM, arm, str(data), str(out)],
                          capture_output=True, text=True, check=True)  # fmt: skip
    return float(done.stdout.strip().splitlines()[-1])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    arms = ("spawn", "forkserver", "in_process")
    with tempfile.TemporaryDirectory() as tmp:
        data = Path(tmp) / "data"
        run_arm("in_process", data, Path(tmp) / "collect")  # collects the data, unmeasured
        times: dict[str, list[float]] = {arm: [] for arm in arms}
        for repeat in range(args.repeats):
            for arm in arms:
                started = time.perf_counter()
                times[arm].append(run_arm(arm, data, Path(tmp) / f"{arm}-{repeat}"))
                print(f"{arm}: {times[arm][-1]:.2f} s ({time.perf_counter() - started:.2f} s "
                      "with the process start)", file=sys.stderr)  # fmt: skip
    median = {arm: round(statistics.median(t), 2) for arm, t in times.items()}
    print(json.dumps({
        "benchmark": "workers", "units": "smoke reproduction (3 pre-trainings, 12 cells)",
        "repeats": args.repeats, "median_s": median,
        "spawn_over_forkserver": round(median["spawn"] / median["forkserver"], 2),
        "spawn_over_in_process": round(median["spawn"] / median["in_process"], 2),
    }))  # fmt: skip


if __name__ == "__main__":
    main()
