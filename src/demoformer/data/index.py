"""The dataset folder's index (``dataset.json``) and the per-task summary of ``demoformer
info``, both read from the task files' attributes (no array is read). The files are the truth:
an index that is unreadable or disagrees with them is rebuilt from them, with a warning."""

from __future__ import annotations

import json
import sys
from pathlib import Path

from demoformer.data.store import SCHEMA_VERSION, TASK_SUFFIX, read_task_lengths
from demoformer.errors import UserError
from demoformer.io.atomic import write_json

INDEX_NAME = "dataset.json"


def build_index(out: Path) -> dict:
    """The index of the task files in ``out``: per task, its file, demonstrations, attempts,
    collection seed and the action noise its expert ran with (DART; 0 for clean demonstrations)."""
    tasks = {}
    for path in sorted(out.glob(f"*{TASK_SUFFIX}")):
        lengths, attrs = read_task_lengths(path)
        tasks[attrs["task"]] = dict(
            file=path.name,
            num_demos=len(lengths),
            attempts=attrs.get("attempts"),
            collection_seed=attrs.get("collection_seed"),
            action_noise=float(attrs.get("action_noise", 0.0)),
        )
    return {"schema_version": SCHEMA_VERSION, "tasks": tasks}


def write_index(out: Path) -> None:
    """Rewrite ``dataset.json``, the small index of the task files in ``out``, atomically."""
    write_json(Path(out) / INDEX_NAME, build_index(Path(out)))


def load_index(data_dir: Path) -> dict:
    """``dataset.json`` of ``data_dir``, checked against the task files; when it is missing,
    unreadable or stale it is rebuilt from them (with a warning on stderr), never half-trusted."""
    path = Path(data_dir) / INDEX_NAME
    fresh = build_index(Path(data_dir))
    try:
        stale = json.loads(path.read_text()) != fresh
        problem = "disagrees with the task files"
    except FileNotFoundError:
        stale, problem = True, "is missing"
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        stale, problem = True, "is unreadable"
    if stale:
        try:
            write_json(path, fresh)
            done = "rebuilt it from the task files"
        except (OSError, UserError):
            done = "could not rewrite it; the task files are used"
        print(f"demoformer: warning: {path} {problem}; {done}", file=sys.stderr)
    return fresh


def dataset_info(data_dir: Path) -> list[dict]:
    """Per task: demonstrations, mean and max length, expert, its action noise (DART), success
    rate and schema version."""
    data_dir = Path(data_dir)
    if not data_dir.is_dir():
        raise UserError(f"{data_dir}: no such dataset folder")
    load_index(data_dir)
    rows = []
    for path in sorted(data_dir.glob(f"*{TASK_SUFFIX}")):
        lengths, attrs = read_task_lengths(path)
        count = len(lengths)
        attempts = int(attrs.get("attempts", count)) or 1
        rows.append(
            dict(
                task=attrs["task"],
                category=attrs.get("category"),
                demos=count,
                mean_length=sum(lengths) / max(count, 1),
                max_length=max(lengths, default=0),
                expert=attrs.get("expert_kind", "scripted"),
                action_noise=float(attrs.get("action_noise", 0.0)),
                expert_success=count / attempts,
                schema_version=attrs["schema_version"],
            )
        )
    if not rows:
        raise UserError(f"{data_dir}: no task files (*.hdf5) in this folder")
    return rows


def format_info(rows: list[dict]) -> str:
    """The table of ``demoformer info``: one line per task."""
    header = f"{'task':<28} {'demos':>6} {'mean len':>9} {'max len':>8} {'expert':>8}"
    lines = [f"{header} {'noise':>6} {'expert ok':>10} schema"]
    for r in rows:
        lines.append(
            f"{r['task']:<28} {r['demos']:>6} {r['mean_length']:>9.1f} {r['max_length']:>8}"
            f" {r['expert']:>8} {r['action_noise']:>6g} {r['expert_success']:>10.1%}"
            f" {r['schema_version']:>6}"
        )
    return "\n".join(lines)
