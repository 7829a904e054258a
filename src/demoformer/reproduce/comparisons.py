"""Episode-level comparisons of a results folder, read from each cell's ``eval.json``: paired
differences between arms and where failed episodes stopped.

Episode i of seed s is the same variation in every arm (its seed is ``eval_seed(s, i)``), so two
arms are compared on the episodes they share (same task, seed and episode), and the 95% interval
of the mean difference is a seeded percentile bootstrap over those paired episodes. "A beats B"
is stated only when that interval excludes zero.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from demoformer.evaluation.phases import PHASES
from demoformer.reproduce.results import ORDERS, SETTING_TITLES, arm_label, cell_dir, rank, sort_key

BOOTSTRAP_SAMPLES = 2000
"""Resamples behind each interval (seeded, so the report is the same on every run)."""

PAIRS = (
    (("reptile", "transformer"), ("multitask", "transformer")),
    (("reptile", "transformer"), ("random", "transformer")),
    (("multitask", "transformer"), ("random", "transformer")),
    (("multitask-noft", "transformer"), ("random", "transformer")),
    (("reptile", "lstm"), ("random", "transformer")),
    (("random", "mlp"), ("random", "transformer")),
    (("reptile", "transformer"), ("random", "mlp")),
    (("multitask", "transformer"), ("random", "mlp")),
    (("reptile", "transformer"), ("reptile", "lstm")),
)
"""(A, B) arms compared: Reptile against Multi-Task, every arm against random initialisation,
the meta-learned transformers against behaviour cloning, the transformer against the LSTM."""

Episodes = dict[tuple, dict[tuple[str, int, int], dict[str, Any]]]


def load_episodes(directory: Path, rows: list[dict[str, Any]]) -> Episodes:
    """Per (setting, init, arch, k): the per-episode records keyed by (task, seed, episode),
    for every results row whose cell folder still holds its ``eval.json``."""
    episodes: Episodes = defaultdict(dict)
    for row in rows:
        key = (row["setting"], row["init"], row["arch"], row["k"])
        path = cell_dir(directory, *key, row["seed"], row["task"]) / "eval.json"
        if path.exists():
            for record in json.loads(path.read_text(encoding="utf-8"))["per_episode"]:
                episodes[key][row["task"], row["seed"], record["episode"]] = record
    return dict(episodes)


def paired_difference(a: np.ndarray, b: np.ndarray, seed: int = 0) -> dict[str, float]:
    """Mean of ``a - b`` over paired episodes with its 95% percentile-bootstrap interval."""
    diff = np.asarray(a, dtype=float) - np.asarray(b, dtype=float)
    if diff.size == 0:
        raise ValueError("no paired episodes")
    rng = np.random.default_rng(seed)
    means = diff[rng.integers(diff.size, size=(BOOTSTRAP_SAMPLES, diff.size))].mean(axis=1)
    low, high = np.quantile(means, [0.025, 0.975])
    return {"mean": float(diff.mean()), "low": float(low), "high": float(high), "n": diff.size}


def across_seeds(differences: list[float]) -> dict[str, float]:
    """Mean of per-pre-training-seed differences with its 95% Student-t interval over the seeds:
    the spread between seeds, which an episode bootstrap leaves out (nan bounds below 2 seeds)."""
    from scipy import stats

    d = np.asarray(differences, dtype=float)
    mean, n = (float(d.mean()) if d.size else float("nan")), int(d.size)
    if n < 2:
        return {"mean": mean, "low": float("nan"), "high": float("nan"), "seeds": n}
    half = float(stats.t.ppf(0.975, n - 1) * d.std(ddof=1) / np.sqrt(n))
    return {"mean": mean, "low": mean - half, "high": mean + half, "seeds": n}


def verdict(diff: dict[str, float]) -> str:
    """ "A > B" or "A < B" when the 95% interval excludes zero, else "no difference"."""
    return "A > B" if diff["low"] > 0 else "A < B" if diff["high"] < 0 else "no difference"


def paired(episodes: Episodes, setting: str, a: tuple, b: tuple, k: int) -> dict | None:
    """The paired difference of success of arm ``a`` over arm ``b`` (each ``(init, arch)``) at
    K over the episodes both ran, or None when they share none."""
    first, second = episodes.get((setting, *a, k)), episodes.get((setting, *b, k))
    shared = sorted(set(first or ()) & set(second or ()))
    if not shared:
        return None
    return paired_difference(
        np.array([first[e]["success"] for e in shared]),
        np.array([second[e]["success"] for e in shared]),
    )


def paired_table(episodes: Episodes) -> str:
    """Markdown rows: per setting, K and pair of arms, the paired difference of success."""
    lines = [
        "| setting | K | A | B | A − B (points) | 95% interval | paired episodes | verdict |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    cells = sorted(
        {(s, k) for s, _, _, k in episodes}, key=lambda c: (rank(c[0], ORDERS["setting"]), c[1])
    )
    for setting, k in cells:
        for a, b in PAIRS:
            d = paired(episodes, setting, a, b, k)
            if d is None:
                continue
            lines.append(
                f"| {SETTING_TITLES.get(setting, setting)} | {k} | {arm_label(*a)} | "
                f"{arm_label(*b)} | "
                f"{100 * d['mean']:+.1f} | [{100 * d['low']:+.1f}, {100 * d['high']:+.1f}] | "
                f"{d['n']} | {verdict(d)} |"
            )
    return "\n".join(lines) if len(lines) > 2 else ""


def failure_table(episodes: Episodes) -> str:
    """Markdown rows: per setting, test task, arm and K, the share of episodes ending in each
    phase (reach, grasp, lift, place failures, and successes)."""
    counts: dict[tuple, dict[str, int]] = defaultdict(lambda: dict.fromkeys(PHASES, 0))
    for (setting, init, arch, k), records in episodes.items():
        for (task, _, _), record in records.items():
            if "phase" in record:
                counts[setting, task, init, arch, k][record["phase"]] += 1
    header = " | ".join(PHASES)
    rule = "| --- " * (5 + len(PHASES)) + "|"
    lines = [f"| setting | task | arm | K | episodes | {header} |", rule]
    for (setting, task, init, arch, k), c in sorted(counts.items(), key=_failure_key):
        n = sum(c.values())
        shares = " | ".join(f"{100 * c[p] / n:.0f}%" for p in PHASES)
        lines.append(f"| {SETTING_TITLES.get(setting, setting)} | {task} | "
                     f"{arm_label(init, arch)} | {k} | {n} | {shares} |")  # fmt: skip
    return "\n".join(lines) if len(lines) > 2 else ""


def _failure_key(item: tuple) -> tuple:
    """The report's order of a (setting, task, init, arch, k) failure row."""
    return sort_key(dict(zip(("setting", "task", "init", "arch", "k"), item[0], strict=True)))
