"""Measure a lever on the VALIDATION tasks of a setting (where defaults are chosen), and, for
calibration only, on its first two test tasks: the reproduction's own pre-training unit and
cells, with any --set overrides, fine-tuned on K demonstrations and evaluated in simulation.
Prints one JSON row per cell and the mean success per (role, K, task) at the end.

Usage (the README's lever table):
    python examples/levers.py OUT --setting push-to-pick-place --arm multitask:transformer \
        --seeds 0,1 --ks 1,5 --episodes 40 [--workers 2] [--data DATA] \
        [--set policy.relative_features=true]
"""

import argparse
import json
from collections import defaultdict
from pathlib import Path

from demoformer.config.args import parse_sets
from demoformer.reproduce.grid import dart_data
from demoformer.reproduce.profiles import build_config, plan
from demoformer.reproduce.run import collect_grid_data
from demoformer.reproduce.studies import run_study, study_units


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out")
    parser.add_argument("--setting", default="push-to-pick-place")
    parser.add_argument("--arm", default="multitask:transformer", help="INIT:ARCH")
    parser.add_argument("--seeds", default="0,1")
    parser.add_argument("--ks", default="1,5")
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--data", default="", help="dataset folder (default: OUT/data)")
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    args = parser.parse_args()
    sizes = {"grid.settings": args.setting, "grid.test_tasks": 2, "grid.ks": args.ks,
             "eval.episodes": args.episodes, "eval.max_steps": 500}  # fmt: skip
    config = build_config("quick", sizes, parse_sets(args.set))
    setting = plan(config)[0]
    init, arch = args.arm.split(":")
    data = args.data or str(Path(args.out) / "data")
    collect_grid_data(config, Path(data), dart_data(config, args.out), args.workers)
    seeds = [int(s) for s in args.seeds.split(",")]
    ks = [int(k) for k in args.ks.split(",")]
    tasks = (*setting.validation, *setting.test)
    units = study_units(config, data, args.out, setting, (init, arch), seeds, ks, tasks)
    means = defaultdict(list)
    for row in run_study(units, args.workers, desc="levers"):
        row["role"] = "validation" if row["task"] in setting.validation else "test"
        means[row["role"], row["k"], row["task"]].append(row["success_rate"])
        print(json.dumps(row), flush=True)
    summary = {f"{r}:K={k}:{t}": sum(v) / len(v) for (r, k, t), v in sorted(means.items())}
    print(json.dumps(summary, indent=1))


if __name__ == "__main__":
    main()
