"""How K-shot success on the VALIDATION tasks grows as pre-training grows along one axis at a
time, from the quick profile's unit (30 demonstrations a task, 2,000 steps, d_model 64):
demonstrations per training task, optimizer steps, width. Test tasks are never touched.

Every run is the reproduction's own pre-training unit and cells, so the study resumes where
it was stopped. Writes OUT/scaling.json (one row per setting x method x axis value) and the
figure (one panel per axis, a line per setting and method, 95% Wilson intervals), and prints
the table of docs/studies.md.

Usage:
    python studies/scaling.py OUT [--axes demos,steps,width] [--seeds 0] [--episodes 40] \
        [--settings within-push,push-to-pick-place] \
        [--arms multitask:transformer,reptile:transformer,reptile:lstm] \
        [--figure docs/scaling.png] [--keep docs/scaling.json] [--set SECTION.FIELD=VALUE ...]

``--keep FILE`` carries over the rows of an earlier ``scaling.json`` (another machine's, say)
that this run does not measure (other axes, settings or methods), so that one table and figure
hold the whole study; a row this run measures again is replaced.

An axis may name its values: ``--axes demos,width:64/128`` (the default: all three of each).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from demoformer.config.args import override, parse_sets
from demoformer.errors import run_script
from demoformer.io.atomic import write_json
from demoformer.policies import build_policy
from demoformer.reproduce.comparisons import load_episodes, paired
from demoformer.reproduce.grid import dart_data
from demoformer.reproduce.profiles import build_config, plan
from demoformer.reproduce.results import pretrain_dir
from demoformer.reproduce.run import collect_grid_data
from demoformer.reproduce.studies import (
    pooled_success,
    pretrain_summary,
    run_study,
    study_cells,
    study_units,
)


def width(d: int) -> dict[str, Any]:
    """Transformer of width ``d`` (feed-forward 2d, as at the quick profile's 64)."""
    return {"policy.d_model": d, "policy.d_ff": 2 * d}


def steps(n: int) -> dict[str, Any]:
    """``n`` optimizer steps, validated four times as the quick profile's 2,000 are."""
    return {"pretrain.steps": n, "pretrain.eval_every": n // 4}


def demos(n: int) -> dict[str, Any]:
    """The first ``n`` demonstrations of each training task."""
    return {"pretrain.demos_per_task": n}


AXES: dict[str, tuple[Callable[[int], dict[str, Any]], tuple[int, ...]]] = {
    "demos": (demos, (30, 100, 300)),
    "steps": (steps, (2000, 8000, 32000)),
    "width": (width, (64, 128, 256)),
}
"""Each axis: the overrides of the quick unit that give a value, and the values measured by
default; the first value of every axis is the quick unit itself (one run serves all three)."""
BASE = {"pretrain.demos_per_task": 30}
"""The quick unit: its 30 demonstrations, read from the larger dataset the demos axis needs."""
UNIT = {"demos": 30, "steps": 2000, "width": 64}


def compute(config, arch: str = "transformer") -> float:
    """Pre-training compute of a configuration, up to a constant: optimizer steps x pairs per
    step x the ``arch`` policy's parameters (the training FLOPs of a step grow with them)."""
    policy = build_policy(dataclasses.replace(config.policy, arch=arch))
    params = sum(p.numel() for p in policy.parameters())
    return config.pretrain.steps * config.pretrain.batch_size * params


def variant_name(axis: str, value: int) -> str:
    """Folder of one point of an axis (the quick unit is shared by the three axes)."""
    return "quick" if UNIT[axis] == value else f"{axis}{value}"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("out", type=Path)
    parser.add_argument("--axes", default="demos,steps,width", help="e.g. demos,width:64/128")
    parser.add_argument("--settings", default="within-push,push-to-pick-place")
    parser.add_argument("--arms", default="multitask:transformer,reptile:transformer",
                        help="pre-training arms, method:arch")  # fmt: skip
    parser.add_argument("--seeds", default="0")
    parser.add_argument("--k", type=int, default=5)
    parser.add_argument("--episodes", type=int, default=40)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--figure", type=Path, default=Path("docs/scaling.png"))
    parser.add_argument("--set", action="append", default=[], metavar="SECTION.FIELD=VALUE")
    parser.add_argument("--keep", type=Path, help="an earlier scaling.json whose rows to keep")
    args = parser.parse_args()
    chosen = {a.partition(":")[0]: a.partition(":")[2] for a in args.axes.split(",")}
    axes = list(chosen)
    values = {a: [int(v) for v in chosen[a].split("/")] if chosen[a] else AXES[a][1] for a in axes}
    seeds = [int(s) for s in args.seeds.split(",")]
    sizes = {"grid.settings": args.settings, "eval.episodes": args.episodes, "eval.max_steps": 500}
    sets = parse_sets(args.set)
    config = build_config("quick", sizes, BASE, sets)
    data = str(args.out / "data")
    most = max(values["demos"]) if "demos" in axes else UNIT["demos"]
    gathering = override(config, {"collect.num_demos": most, "grid.ks": str(args.k)})
    dart = dart_data(config, str(args.out))  # every variant pre-trains on the same noisy data
    collect_grid_data(gathering, Path(data), dart, args.workers, tested=False)

    points = {(a, v): variant_name(a, v) for a in axes for v in values[a]}
    units, where = {}, {}
    for (axis, value), name in points.items():
        shared = {"pretrain.train_data": dart} if dart else {}
        variant = build_config("quick", sizes, BASE, AXES[axis][0](value), sets, shared)
        out = str(args.out / name)
        for setting in plan(variant):
            for method, arch in (a.split(":") for a in args.arms.split(",")):
                tag = f"{name}/{setting.name}/{method}-{arch}/"
                cells = study_cells(setting, (method, arch), seeds, [args.k], setting.validation)
                for unit in study_units(variant, data, out, setting, cells, tag=tag):
                    units.setdefault(unit.key, unit)
                where[axis, value, setting.name, method, arch] = (out, tag, compute(variant, arch))
    rows = run_study(list(units.values()), args.workers, desc="scaling")

    table, unit_compute = [], compute(config)
    for (axis, value, setting, method, arch), (out, tag, flops) in where.items():
        cells = [r for r in rows if r["key"].startswith(tag)]
        runs = [pretrain_dir(Path(out), setting, method, arch, s) for s in seeds]
        val_loss = [pretrain_summary(r)["best_val_loss"] for r in runs]
        table.append(dict(axis=axis, value=value, setting=setting, method=method, arch=arch,
                          **pooled_success(cells), val_loss=sum(val_loss) / len(val_loss),
                          compute=flops / unit_compute, seeds=len(seeds), k=args.k))  # fmt: skip
    pairs = claims(rows, where, args.k)
    command = vars(args) | {"out": str(args.out), "figure": str(args.figure), "keep": None}
    if args.keep:  # the kept rows' own command goes with them
        earlier = json.loads(args.keep.read_text())
        table = kept(earlier["rows"], table, point) + table
        pairs = kept(earlier.get("claims", []), pairs, compared) + pairs
        command["keep"] = {"file": str(args.keep), "command": earlier.get("command")}
    write_json(args.out / "scaling.json", {"rows": table, "claims": pairs, "command": command})
    plot(table, args.figure)
    print_table(table)
    print_claims(pairs)


CLAIMS = ((("reptile", "transformer"), ("reptile", "lstm")),
          (("reptile", "transformer"), ("multitask", "transformer")))  # fmt: skip
"""The paper's two claims as paired comparisons: the transformer ahead of the LSTM (both
meta-trained with Reptile), and Reptile ahead of Multi-Task (both transformers)."""


def claims(rows: list[dict[str, Any]], where: dict, k: int) -> list[dict[str, Any]]:
    """At each point (axis value and setting) where both arms of a claim ran: the paired
    difference of their success over the episodes both ran (the same variations, seeds and
    demonstrations), with its 95% bootstrap interval over episodes."""
    points = {}
    for (axis, value, setting, _, _), (out, tag, _) in where.items():
        points[axis, value, setting] = (Path(out), "/".join(tag.split("/")[:2]) + "/")
    found = []
    for (axis, value, setting), (out, prefix) in points.items():
        episodes = load_episodes(out, [r for r in rows if r["key"].startswith(prefix)])
        for a, b in CLAIMS:
            difference = paired(episodes, setting, a, b, k)
            if difference is not None:
                found.append(dict(point=f"{axis}={value} {setting}", a=":".join(a),
                                  b=":".join(b), **difference))  # fmt: skip
    return found


def print_claims(pairs: list[dict[str, Any]]) -> None:
    """The paired comparisons as a markdown table (points of success, 95% interval)."""
    print("| point | A | B | A - B, points [95% CI] | paired episodes |")
    print("| --- | --- | --- | --- | --- |")
    for c in pairs:
        ci = f"{100 * c['mean']:+.1f} [{100 * c['low']:+.1f}, {100 * c['high']:+.1f}]"
        print(f"| {c['point']} | {c['a']} | {c['b']} | {ci} | {c['n']} |")


def kept(earlier: list[dict[str, Any]], new: list[dict[str, Any]], key: Callable) -> list[dict]:
    """The entries of an earlier study that this run does not measure again (the same ``key``:
    ``point`` for rows, ``compared`` for claims), in their order."""
    measured = {key(entry) for entry in new}
    return [entry for entry in earlier if key(entry) not in measured]


def compared(claim: dict[str, Any]) -> tuple:
    """What a claim compares: its point and its two arms."""
    return (claim["point"], claim["a"], claim["b"])


def point(row: dict[str, Any]) -> tuple:
    """What a row measures: axis, value, setting, method, architecture (rows written before
    the architecture was recorded are the transformer's)."""
    return (row["axis"], row["value"], row["setting"], row["method"], arm_arch(row))


def arm_arch(row: dict[str, Any]) -> str:
    """The row's architecture (transformer for rows that predate the field)."""
    return row.get("arch", "transformer")


def arm_label(row: dict[str, Any]) -> str:
    """The row's arm as the table and figure name it: the method, and a non-transformer
    architecture beside it."""
    arch = arm_arch(row)
    return row["method"] if arch == "transformer" else f"{row['method']} {arch}"


def plot(table: list[dict[str, Any]], path: Path) -> None:
    """One panel per axis: validation success against the axis value, a line per setting and
    method, with 95% intervals."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    axes = list(dict.fromkeys(r["axis"] for r in table))
    fig, panels = plt.subplots(1, len(axes), figsize=(4.2 * len(axes), 3.4), squeeze=False)
    labels = {"demos": "demonstrations per training task", "steps": "optimizer steps",
              "width": "d_model"}  # fmt: skip
    for panel, axis in zip(panels[0], axes):
        lines = dict.fromkeys((r["setting"], arm_label(r)) for r in table if r["axis"] == axis)
        for setting, method in lines:
            rs = sorted((r for r in table if r["axis"] == axis and r["setting"] == setting
                         and arm_label(r) == method), key=lambda r: r["value"])  # fmt: skip
            x = [r["value"] for r in rs]
            y = [100 * r["success"] for r in rs]
            err = [[100 * (r["success"] - r["ci_low"]) for r in rs],
                   [100 * (r["ci_high"] - r["success"]) for r in rs]]  # fmt: skip
            panel.errorbar(x, y, yerr=err, marker="o", capsize=3, label=f"{method}, {setting}")
        panel.set_xscale("log")
        values = sorted({r["value"] for r in table if r["axis"] == axis})
        panel.set_xticks(values, labels=[f"{v:,}" for v in values])
        panel.minorticks_off()
        panel.set_xlabel(labels[axis])
        panel.set_ylim(0, 105)
        panel.grid(alpha=0.3)
    panels[0][0].set_ylabel(f"validation success, K = {table[0]['k']} (%)")
    panels[0][-1].legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)


def print_table(table: list[dict[str, Any]]) -> None:
    """The scaling table of docs/studies.md (markdown) and the rows as JSON."""
    print("| axis | value | compute | setting | method | validation success (95% CI) | val L_bc |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for r in table:
        ci = f"{100 * r['success']:.1f}% ({100 * r['ci_low']:.0f}-{100 * r['ci_high']:.0f})"
        where = f"| {r['axis']} | {r['value']} | {r['compute']:.1f}x | {r['setting']} |"
        print(f"{where} {arm_label(r)} | {ci} | {r['val_loss']:.3f} |")
    print(json.dumps(table))


if __name__ == "__main__":
    run_script(main)
