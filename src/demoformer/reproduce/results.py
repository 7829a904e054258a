"""The results table of a reproduction (``results.csv``, one row per cell): its columns, the
labels of settings, initialisations and architectures, and the aggregates the report shows.

"±" values are the standard deviation over seeds of the per-seed success rate (itself the mean
over the test tasks), as population standard deviation (numpy's ``ddof=0``).
"""

from __future__ import annotations

import csv
import io
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from demoformer.errors import UserError
from demoformer.evaluation.metrics import metric_columns, report_columns
from demoformer.io.atomic import write_bytes_atomic

__all__ = ["columns", "load_results", "report_columns", "write_results"]

RESULTS_FILE = "results.csv"
META_FILE = "reproduce.json"
ROW_KEY = ("setting", "init", "arch", "k", "seed", "task")
"""The columns that name a row's cell: setting, init, arch, k, seed, task."""
CONVERTERS = {"k": int, "seed": int, "episodes": int}


def columns() -> tuple[str, ...]:
    """The columns of ``results.csv``: the cell, every registered metric's, the episodes."""
    return (*ROW_KEY, *metric_columns(), "episodes")


SETTING_TITLES = {
    "within-push": "Transfer within Push",
    "push-to-pick-place": "Push → Pick-Place",
    "reach-to-pick-place": "Reach → Pick-Place",
    "ml10": "ML10 task lists (goal-observable)",
    "ml45": "ML45 task lists (goal-observable)",
}
INIT_LABELS = {
    "random": "Random init",
    "reptile": "Reptile",
    "multitask": "Multi-Task",
    "multitask-noft": "Multi-Task, no fine-tuning",
}
ORDERS = {"setting": list(SETTING_TITLES), "init": list(INIT_LABELS)}
"""The paper's order of settings and initialisations; architectures follow their registration
(``policy_labels``)."""
CELL = ("setting", "init", "arch", "k")
TASK_CELL = ("setting", "task", "init", "arch", "k")
Arm = tuple[str, str, str]  # (init, arch, legend label)


def pretrain_dir(out: Path, setting: str, method: str, arch: str, seed: int) -> Path:
    """Run folder of one pre-training."""
    return out / "pretrain" / setting / f"{method}-{arch}" / f"seed{seed}"


def cell_dir(out: Path, setting: str, init: str, arch: str, k: int, seed: int, task: str) -> Path:
    """Run folder of one fine-tune-and-evaluate cell."""
    return out / "cells" / setting / f"{init}-{arch}" / f"k{k}" / f"seed{seed}" / task


def write_results(path: Path, rows: list[dict]) -> None:
    """Write ``results.csv`` (one row per cell, in grid order) atomically."""
    buffer = io.StringIO()
    names = columns()
    writer = csv.DictWriter(buffer, fieldnames=names, lineterminator="\n")
    writer.writeheader()
    for row in sorted(rows, key=lambda r: tuple(str(r[c]) for c in ROW_KEY)):
        writer.writerow({c: "" if row.get(c) is None else row[c] for c in names})
    write_bytes_atomic(path, buffer.getvalue().encode())


def load_results(directory: str | Path) -> list[dict[str, Any]]:
    """The rows of ``directory/results.csv``, with numeric fields as int or float; a metric
    column that an older file lacks (or leaves empty) reads as None."""
    path = Path(directory) / RESULTS_FILE
    try:
        with open(path, newline="", encoding="utf-8") as f:
            reader = csv.DictReader(f)
            missing = [c for c in (*ROW_KEY, "episodes") if c not in (reader.fieldnames or [])]
            if missing:
                raise UserError(f"{path}: malformed header, missing column(s) {', '.join(missing)}")
            return [_parse_row(path, reader.line_num, row) for row in reader]
    except (OSError, csv.Error, UnicodeDecodeError) as e:
        raise UserError(f"{path}: cannot read ({getattr(e, 'strerror', None) or e})") from e


def _parse_row(path: Path, line: int, row: dict[str | None, Any]) -> dict[str, Any]:
    """One CSV row with its numeric fields converted; UserError naming the line if malformed."""
    if None in row or None in row.values() or any(row[c] == "" for c in (*ROW_KEY, "episodes")):
        raise UserError(f"{path}: line {line}: wrong number of fields or an empty field")
    try:
        parsed = {c: CONVERTERS.get(c, str)(row[c]) for c in (*ROW_KEY, "episodes")}
        for c in metric_columns():
            parsed[c] = float(row[c]) if row.get(c) not in (None, "") else None
    except ValueError as e:
        raise UserError(f"{path}: line {line}: {e}") from None
    if parsed["success_rate"] is not None and not 0.0 <= parsed["success_rate"] <= 1.0:
        raise UserError(f"{path}: line {line}: success_rate {parsed['success_rate']} not in [0, 1]")
    return parsed


def rank(value: str, order: list[str]) -> tuple[int, str]:
    """Sort key: known values in their listed order, then unknown ones alphabetically."""
    return (order.index(value) if value in order else len(order), value)


def arm_label(init: str, arch: str) -> str:
    """A readable name of an (init, arch) arm, e.g. "Reptile Transformer"."""
    return f"{INIT_LABELS.get(init, init)} {policy_labels().get(arch, arch)}"


def policy_labels() -> dict[str, str]:
    """The registered architectures and their labels, in registration order. Imported when a
    label is needed, so that reading and checking a results file does not import torch."""
    from demoformer.policies import POLICY_LABELS

    return POLICY_LABELS


def sort_key(cell: dict[str, Any]) -> tuple:
    """Sort key of a cell: setting, task (if any), init and arch in paper order, then K."""
    setting, init = (rank(cell[key], order) for key, order in ORDERS.items())
    arch = rank(cell["arch"], list(policy_labels()))
    return (setting, cell.get("task", ""), init, arch, cell["k"])


def aggregate(rows: list[dict[str, Any]], column: str = "success_rate") -> list[dict[str, Any]]:
    """Per (setting, init, arch, k): ``mean`` and ``std`` (ddof=0) over seeds of the per-seed
    mean of ``column`` (success) over tasks, with ``n_seeds``, total ``episodes`` and
    ``seed_means`` by seed; rows without a value of ``column`` are left out."""
    per_seed: dict[tuple, dict[int, list[float]]] = defaultdict(lambda: defaultdict(list))
    episodes: dict[tuple, int] = defaultdict(int)
    for row in (r for r in rows if r.get(column) is not None):
        cell = tuple(row[c] for c in CELL)
        per_seed[cell][row["seed"]].append(row[column])
        episodes[cell] += row["episodes"]
    cells = []
    for cell, seeds in per_seed.items():
        means = [float(np.mean(seeds[seed])) for seed in sorted(seeds)]
        stats = {"mean": float(np.mean(means)), "std": float(np.std(means, ddof=0))}
        extra = {"n_seeds": len(means), "episodes": episodes[cell], "seed_means": means}
        cells.append({**dict(zip(CELL, cell)), **stats, **extra})
    return sorted(cells, key=sort_key)


def per_task(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (setting, task, init, arch, k): the mean success over seeds, as ``mean``."""
    groups: dict[tuple, list[float]] = defaultdict(list)
    for row in rows:
        groups[tuple(row[c] for c in TASK_CELL)].append(row["success_rate"])
    cells = [{**dict(zip(TASK_CELL, key)), "mean": float(np.mean(v))} for key, v in groups.items()]
    return sorted(cells, key=sort_key)
