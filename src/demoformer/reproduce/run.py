"""The paper's grid in one command: settings x initialisations x architectures x K x seeds x
test tasks. Collects the demonstrations, runs every unit of the grid (``grid``) on the local
cores or on Ray, and writes ``results.csv`` and the report. A re-run skips finished units."""

from __future__ import annotations

import dataclasses
import os
import shlex
import sys
import time
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

from demoformer.backends import Unit, busy_fraction, run_units
from demoformer.config import SCHEMA_VERSION, Config
from demoformer.config.args import as_dict
from demoformer.config.compat import normalize
from demoformer.data.collect import collect
from demoformer.data.store import task_file
from demoformer.errors import UserError
from demoformer.io.atomic import read_json, write_json
from demoformer.io.lock import folder_lock
from demoformer.io.platform import package_versions
from demoformer.reproduce.grid import dart_data, grid, run_cell
from demoformer.reproduce.profiles import plan
from demoformer.reproduce.report import write_report
from demoformer.reproduce.results import META_FILE, RESULTS_FILE, write_results

WHERE = ("parallel",)
"""Sections that say where units run, not what they compute: a resumed reproduction may change
them."""


def _what(tree: dict) -> dict:
    """The saved tree, read by the one compatibility rule (``config.compat``), less the
    sections that only say where units run and the data folder."""
    tree = normalize(tree, Config)
    for section in WHERE:
        tree.pop(section, None)
    tree.get("grid", {}).pop("data", None)
    return tree


def collect_grid_data(
    config: Config, data: Path, dart: str, workers: int, tested: bool = True
) -> None:
    """Collect what the grid reads: the pre-training tasks' clean demonstrations (at least
    max K) and max K of each task that is only tested (unless ``tested`` is False: studies of
    validation tasks), into ``data``; with ``collect.action_noise``, the train tasks'
    noise-injected ones too, into ``dart``."""
    plans = plan(config)
    pretraining = sorted({t for p in plans for t in (*p.train, *p.validation)})
    test_only = sorted({t for p in plans for t in p.test if tested} - set(pretraining))
    max_k = max(config.grid.ks)
    clean = dataclasses.replace(config.collect, action_noise=0.0)
    count = max(config.collect.num_demos, max_k)
    for tasks, n in ((pretraining, count), (test_only, max_k)):
        if tasks:
            collect(tasks, data, clean, num_demos=n, workers=workers)
    if dart:
        train = sorted({t for p in plans for t in p.train})
        collect(train, Path(dart), config.collect, num_demos=count, workers=workers)
    missing = [t for t in (*pretraining, *test_only) if not task_file(data, t).exists()]
    if missing:
        raise UserError(
            f"no demonstrations of {', '.join(missing)}: their experts succeed too rarely;"
            " train them longer (demoformer expert train --timesteps) or choose other --settings"
        )


def reproduce(out: Path | str, config: Config, profile_name: str = "") -> Path:
    """Run (or resume) the whole reproduction of ``config`` into ``out`` and write its report;
    ``out`` is locked meanwhile (a second reproduction into it waits, then resumes)."""
    with folder_lock(out, "reproduce"):
        return _reproduce(Path(out), config, profile_name)


def _reproduce(out: Path, config: Config, profile_name: str) -> Path:
    """``reproduce`` once ``out`` is locked."""
    start = time.monotonic()
    info_path = out / META_FILE
    info = read_json(info_path) if info_path.exists() else {}
    resolved = {"schema_version": SCHEMA_VERSION, **as_dict(config)}
    if info and _what(info.get("config", {})) != _what(resolved):
        raise UserError(f"{out}: holds a reproduction with other options; use another --out")
    command = " ".join(["demoformer", *map(shlex.quote, sys.argv[1:])])
    info.update(command=info.get("command") or command, profile_name=profile_name,
                config=resolved,
                backend=config.parallel.backend, versions=package_versions(),
                started=info.get("started") or _now(), finished=None,
                wall_time_s=info.get("wall_time_s", 0.0))  # fmt: skip
    write_json(info_path, info)
    parallel = config.parallel
    workers = parallel.workers or os.cpu_count() or 1
    data = Path(config.grid.data) if config.grid.data else out / "data"
    collect_grid_data(config, data, dart_data(config, str(out)), workers)
    rows: dict[str, dict] = {}
    earlier = info["wall_time_s"]

    def record(unit: Unit, result: Any) -> None:
        if unit.fn is run_cell:
            rows[unit.key] = result
            write_results(out / RESULTS_FILE, list(rows.values()))
        info["wall_time_s"] = earlier + time.monotonic() - start  # a killed run counts to here
        write_json(info_path, info)

    spans: dict[str, tuple[float, float]] = {}
    progress: list[tuple[float, float, float]] = []
    units_start = time.time()
    try:
        units = grid(config, str(data), str(out))
        run_units(units, parallel.backend, workers, parallel.address or None, on_result=record,
                  retries=parallel.retries, spans=spans, progress=progress)  # fmt: skip
    finally:
        info["wall_time_s"] = earlier + time.monotonic() - start
        units_wall = time.time() - units_start
        info.update(units_wall_s=units_wall, unit_seconds=sum(e - s for s, e in spans.values()),
                    core_busy_fraction=busy_fraction(spans, workers, units_wall),
                    progress=[[round(x, 4) for x in point] for point in progress])  # fmt: skip
        write_json(info_path, info)
    info["finished"] = _now()
    write_json(info_path, info)
    write_report(out)
    return out


def _now() -> str:
    return datetime.now(UTC).isoformat(timespec="seconds")
