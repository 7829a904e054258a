"""What the reproduction tests share: the smoke profile's configuration and reading its results."""

from __future__ import annotations

import csv
import shutil

from demoformer.reproduce.profiles import build_config

ARMS = "reptile:transformer,random:mlp"
"""Two of the smoke grid's six arms, in its order, one of them pre-trained: the grid of the tests
that run a reproduction again (killed midway), to compare with the same cells of ``local_run``."""


def smoke(data, overrides: dict | None = None, **parallel):
    """The smoke profile reading ``data`` (with ``overrides``), its units run as
    ``parallel`` says."""
    layer = {"grid.data": str(data), **(overrides or {})}
    return build_config("smoke", layer, {f"parallel.{k}": v for k, v in parallel.items()})


def few_arms(data, **parallel):
    """The smoke profile on the ``ARMS`` alone."""
    return smoke(data, {"grid.arms": ARMS}, **parallel)


def data_copy(small_data, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(small_data, data)
    return data


def read_rows(out):
    with open(out / "results.csv") as f:
        return list(csv.DictReader(f))


def rows_of_arms(out, arms: str = ARMS, ks: str | None = None):
    """The rows of ``out``'s results that belong to the ``arms`` (at the ``ks``: all if None)."""
    return [r for r in read_rows(out) if f"{r['init']}:{r['arch']}" in arms.split(",")
            and (ks is None or r["k"] in ks.split(","))]  # fmt: skip


def cell_results(out):
    return {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("eval.json")}
