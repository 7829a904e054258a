"""How busy the grid keeps the cores: ``core_busy_fraction``, the worker-seconds spent inside
units over workers x the wall time of the units' phase.

* measured: ``demoformer reproduce --profile smoke`` into a temporary folder (its collection
  done first, outside the measured phase), the fraction read from its ``reproduce.json``;
* simulated for a profile's grid (default quick, 2 workers) with given unit durations: the
  former scheduling (every ready unit queued at once in grid order, a pre-training's cells
  queued behind everything already waiting) against ``backends.priority`` (units others wait
  for first, at most one unit a worker in flight). Durations are assumptions, printed with it.

Prints one JSON line last. ``.venv/bin/python benchmarks/grid.py [--no-smoke]
[--pretrain-s 150] [--lstm-pretrain-s 120] [--cell-s 12]``
"""

from __future__ import annotations

import argparse
import heapq
import json
import subprocess
import sys
import tempfile
from pathlib import Path

from demoformer.backends import Unit, priority
from demoformer.io.atomic import read_json
from demoformer.reproduce.grid import grid, run_pretrain
from demoformer.reproduce.profiles import build_config
from demoformer.reproduce.results import META_FILE


def simulate(units: list[Unit], durations: dict[str, float], workers: int, fifo: bool) -> float:
    """The busy fraction of running ``units`` on ``workers`` with the given durations, by the
    former FIFO queue (``fifo``) or by ``priority``."""
    order = priority(units) if not fifo else {u.key: (0, i) for i, u in enumerate(units)}
    waiting, queue, done, clock, busy = list(units), [], set(), 0.0, 0.0
    running: list[tuple[float, str]] = []
    queued = 0
    while waiting or queue or running:
        ready = [u for u in waiting if u.after is None or u.after in done]
        for u in sorted(ready, key=lambda u: order[u.key]):
            waiting.remove(u)
            queue.append((queued, u.key) if fifo else (order[u.key], u.key))
            queued += 1
        queue.sort()
        while queue and len(running) < workers:
            _, key = queue.pop(0)
            heapq.heappush(running, (clock + durations[key], key))
            busy += durations[key]
        clock, key = heapq.heappop(running)
        done.add(key)
    return busy / (workers * clock)


def smoke_fraction() -> float:
    """``core_busy_fraction`` of a smoke reproduction in a temporary folder."""
    command = [sys.executable, "-c", "import sys; from demoformer.cli import main; main()",
               "reproduce", "--profile", "smoke"]  # fmt: skip
    with tempfile.TemporaryDirectory() as tmp:
        data = ["--set", f"grid.data={tmp}/data"]
        subprocess.run([*command, "--out", f"{tmp}/warm", *data], check=True, capture_output=True)
        subprocess.run([*command, "--out", f"{tmp}/run", *data], check=True, capture_output=True)
        return read_json(Path(tmp) / "run" / META_FILE)["core_busy_fraction"]


def main() -> None:
    """Measure the smoke profile, simulate the chosen profile, print the JSON summary last."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--profile", default="quick")
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--pretrain-s", type=float, default=150.0)
    parser.add_argument("--lstm-pretrain-s", type=float, default=120.0)
    parser.add_argument("--cell-s", type=float, default=12.0)
    parser.add_argument("--no-smoke", action="store_true")
    args = parser.parse_args()
    units = grid(build_config(args.profile), "data", "out")
    durations = {
        u.key: (args.lstm_pretrain_s if "lstm" in u.key else args.pretrain_s)
        if u.fn is run_pretrain else args.cell_s
        for u in units
    }  # fmt: skip
    summary = {
        f"{args.profile}_simulated_busy_before": simulate(units, durations, args.workers, True),
        f"{args.profile}_simulated_busy_after": simulate(units, durations, args.workers, False),
        "assumed_s": {
            "pretrain": args.pretrain_s,
            "lstm_pretrain": args.lstm_pretrain_s,
            "cell": args.cell_s,
        },  # fmt: skip
        "units": len(units),
        "workers": args.workers,
    }
    if not args.no_smoke:
        summary["core_busy_fraction"] = smoke_fraction()
    print(json.dumps(summary))


if __name__ == "__main__":
    main()
