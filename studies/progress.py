"""How truthful was a reproduction's progress bar? From `reproduce.json`'s `progress` (after each
unit that ran: seconds elapsed, fraction done, estimated total seconds), the bar's estimate of
the total time over the time the run took, at the first unit past each tenth of the work, and
the worst factor (estimate over actual, or its inverse) from 10% on.

Usage: python studies/progress.py RESULTS [--from 0.1]
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from demoformer.errors import UserError, run_script


def estimate_ratios(progress: list[list[float]]) -> list[tuple[float, float]]:
    """(fraction done, estimated total over actual total) after each unit; the actual total is
    the elapsed time at the last unit."""
    if not progress:
        raise UserError("reproduce.json has no progress: no unit ran in its last invocation")
    actual = progress[-1][0]
    return [(fraction, estimate / actual) for _, fraction, estimate in progress]


def worst_factor(ratios: list[tuple[float, float]], start: float) -> float:
    """The largest factor by which the estimate missed, over the points from ``start`` on."""
    return max(max(r, 1 / r) for fraction, r in ratios if fraction >= start)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", type=Path)
    parser.add_argument("--from", dest="start", type=float, default=0.1)
    args = parser.parse_args()
    path = args.results / "reproduce.json"
    if not path.is_file():
        raise UserError(f"{path}: not found; give a reproduction's results folder")
    progress = json.loads(path.read_text()).get("progress") or []
    ratios = estimate_ratios(progress)
    print("| done | elapsed | estimated total | estimate / actual |")
    print("| --- | --- | --- | --- |")
    shown = 0.0
    for (elapsed, fraction, estimate), (_, ratio) in zip(progress, ratios):
        if fraction >= shown:
            print(f"| {fraction:.0%} | {elapsed / 60:.1f} min | {estimate / 60:.1f} min |"
                  f" {ratio:.2f} |")  # fmt: skip
            shown = round(fraction, 1) + 0.1
    worst = worst_factor(ratios, args.start)
    summary = {"actual_s": progress[-1][0], "units": len(progress)}
    print(json.dumps(summary | {"worst_factor_from": args.start, "worst_factor": round(worst, 3)}))


if __name__ == "__main__":
    run_script(main)
