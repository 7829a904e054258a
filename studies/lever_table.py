"""Does a lever beat the defaults on the validation tasks? Pairs each lever study (a folder of
``studies/levers.py``) with the base study episode by episode (same task, pre-training seed and
evaluation episode, so the same variation), and prints success per study and the paired
difference to the base with its 95% bootstrap interval over episodes, per task and pooled; with
two or more pre-training seeds, also the difference per seed and its 95% t interval across
seeds (the seeds' spread, which the episodes' interval leaves out).

A study may be several folders of disjoint seeds joined by ``+`` (``base+base-s23``).

Usage: python studies/lever_table.py BASE LEVER [LEVER ...] --json OUT.json
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

from demoformer.errors import UserError, run_script
from demoformer.io.atomic import write_json
from demoformer.reproduce.comparisons import across_seeds, paired_difference, verdict


def episodes(study: str) -> dict[tuple[str, int, int, int], bool]:
    """(task, K, seed, episode) -> success, over every cell of a lever study (its folders joined
    by ``+``, which must hold disjoint seeds)."""
    out: dict[tuple[str, int, int, int], bool] = {}
    for folder in study.split("+"):
        found = {}
        for path in Path(folder).glob("cells/*/*/k*/seed*/*/eval.json"):
            k, seed, task = int(path.parts[-4][1:]), int(path.parts[-3][4:]), path.parts[-2]
            for record in json.loads(path.read_text())["per_episode"]:
                found[task, k, seed, record["episode"]] = bool(record["success"])
        if not found:
            raise UserError(f"{folder}: no evaluated cells")
        if found.keys() & out.keys():
            raise UserError(f"{study}: {folder} repeats seeds of the folders before it")
        out |= found
    return out


def compare(base: dict, lever: dict, tasks: list[str | None]) -> list[dict]:
    """Per task (None: pooled), both success rates and the paired difference."""
    rows = []
    for task in tasks:
        keys = sorted(k for k in base.keys() & lever.keys() if task in (None, k[0]))
        a = np.array([lever[k] for k in keys], dtype=float)
        b = np.array([base[k] for k in keys], dtype=float)
        d = paired_difference(a, b)
        seeds = np.array([k[2] for k in keys])
        per_seed = {int(s): float((a - b)[seeds == s].mean()) for s in np.unique(seeds)}
        rows.append(dict(task=task or "pooled", lever=float(a.mean()), base=float(b.mean()),
                         difference=d, verdict=verdict(d), per_seed=per_seed,
                         across_seeds=across_seeds(list(per_seed.values()))))  # fmt: skip
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("base", help="the base study's folder (folders joined by +)")
    parser.add_argument("levers", nargs="+", help="lever study folders (each may join by +)")
    parser.add_argument("--json", type=Path, required=True)
    args = parser.parse_args()
    base = episodes(args.base)
    tasks = [*sorted({k[0] for k in base}), None]
    table = {name(lever): compare(base, episodes(lever), tasks) for lever in args.levers}
    write_json(args.json, {"base": args.base, "levers": table})
    print("| lever | task | lever % | base % | lever - base (95% interval) | paired episodes "
          "| across seeds (95% t interval) | seeds |")  # fmt: skip
    print("| --- | --- | --- | --- | --- | --- | --- | --- |")
    for lever, rows in table.items():
        for r in rows:
            d, s = r["difference"], r["across_seeds"]
            print(f"| {lever} | {r['task']} | {100 * r['lever']:.1f} | {100 * r['base']:.1f} | "
                  f"{interval(d)} | {d['n']} | {interval(s)} | {s['seeds']} |")  # fmt: skip


def name(study: str) -> str:
    """A study's name in the table: its folders' names, joined by +."""
    return "+".join(Path(folder).name for folder in study.split("+"))


def interval(d: dict) -> str:
    """A difference and its interval in points, e.g. ``+7.5 [+1.2, +13.8]``."""
    return f"{100 * d['mean']:+.1f} [{100 * d['low']:+.1f}, {100 * d['high']:+.1f}]"


if __name__ == "__main__":
    run_script(main)
