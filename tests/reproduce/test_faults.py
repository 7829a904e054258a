"""A reproduction survives faults with the same results: a Ray worker killed on a half-written
pre-training, the whole reproduction killed and resumed without redoing finished cells, and a
cell killed between its policy files."""

from __future__ import annotations

import importlib
import json
import os
import pickle
import signal
import sys
from pathlib import Path

import pytest

from demoformer.backends import Unit
from demoformer.reproduce import run as run_module
from demoformer.reproduce.cells import Cell
from demoformer.reproduce.grid import grid, pretrain_config, run_cell, run_pretrain
from demoformer.reproduce.run import reproduce

from .smoke_runs import ARMS, cell_results, few_arms, read_rows, rows_of_arms, smoke

ONE_CELL = {"grid.arms": "reptile:transformer", "grid.ks": "1"}
"""The smoke grid cut to one pre-training and its cell."""


@pytest.mark.sim
def test_ray_backend_gives_the_same_results_after_a_killed_worker(
    local_run, tmp_path, monkeypatch, ray_address, forked
):
    """A pre-training SIGKILLed midway leaves its folder half-written; on Ray, the worker that
    takes the unit dies too; Ray runs the unit again, it resumes the folder, and the results are
    those of the same cell in the smoke reproduction run here."""
    ray = pytest.importorskip("ray")
    here, data = local_run
    marker = tmp_path / "killed"

    def grid_with_a_fault(*args):
        units = grid(*args)
        victim = next(u for u in units if u.fn is run_pretrain)
        run_dir = Path(pretrain_config(*victim.args).pretrain.out)
        child = forked(lambda: victim.fn(*victim.args))
        child.kill_when((run_dir / "metrics.jsonl").exists)  # had it ended first: at its end
        victim.fn, victim.args = DieOnce(victim, marker), ()
        return units

    monkeypatch.setattr(run_module, "grid", grid_with_a_fault)
    ray.cloudpickle.register_pickle_by_value(sys.modules[DieOnce.__module__])
    on_ray = smoke(data, ONE_CELL, backend="ray", workers=1, address=ray_address)
    ray_out = reproduce(tmp_path / "ray", on_ray, "smoke")
    assert marker.exists()  # the unit's first attempt ran, and its worker was killed
    assert read_rows(ray_out) == rows_of_arms(here, ONE_CELL["grid.arms"], ONE_CELL["grid.ks"])


class DieOnce:
    """A unit whose first attempt SIGKILLs its own worker process as it starts, before the
    unit's function and arguments are unpickled (so that only the worker that Ray starts in its
    place imports torch and Meta-World, which the arguments' configuration classes need);
    later attempts run it."""

    def __init__(self, unit: Unit, marker: Path):
        self.module, self.name, self.marker = unit.fn.__module__, unit.fn.__name__, marker
        self.args = pickle.dumps(unit.args)

    def __call__(self):
        if not self.marker.exists():
            self.marker.write_text(str(os.getpid()))
            os.kill(os.getpid(), signal.SIGKILL)
        return getattr(importlib.import_module(self.module), self.name)(*pickle.loads(self.args))


@pytest.mark.sim
def test_killed_reproduction_resumes_without_redoing_cells(local_run, tmp_path, forked_command):
    out, data = local_run
    killed = tmp_path / "killed"
    proc = forked_command("reproduce", "--profile", "smoke", "--out", killed, "--data", data,
                          "--set", f"grid.arms={ARMS}", "--set", "parallel.workers=1")  # fmt: skip
    proc.kill_when(lambda: list((killed / "cells").rglob("eval.json")), timeout=180)
    finished = cell_results(killed)
    assert finished, "the reproduction was killed before any cell finished"
    killed_for = json.loads((killed / "reproduce.json").read_text())["wall_time_s"]
    assert killed_for > 0  # the killed invocation's time, to its last finished unit, counts
    reproduce(killed, few_arms(data, workers=1), "smoke")
    after = cell_results(killed)
    assert all(after[p] == t for p, t in finished.items())  # finished cells were not redone
    assert read_rows(killed) == rows_of_arms(out)
    assert json.loads((killed / "reproduce.json").read_text())["wall_time_s"] > killed_for


@pytest.mark.sim
def test_cell_killed_between_its_policy_files_is_redone_to_the_same_result(
    small_data, tmp_path, monkeypatch
):
    from demoformer.policies import checkpoint

    config, data = smoke(small_data), str(small_data)
    cell = Cell("reach-to-pick-place", "random", "mlp", 1, 0, "pick-place-v3")
    whole = run_cell(config, data, str(tmp_path / "whole"), cell)

    def killed(*args, **kwargs):  # the process dies after policy.json, before the weights
        raise KeyboardInterrupt

    with monkeypatch.context() as patch:
        patch.setattr(checkpoint, "save_tensors_atomic", killed)
        with pytest.raises(KeyboardInterrupt):
            run_cell(config, data, str(tmp_path / "killed"), cell)
    run = next((tmp_path / "killed" / "cells").rglob("policy.json")).parent
    assert not (run / "model.safetensors").exists()
    assert run_cell(config, data, str(tmp_path / "killed"), cell) == whole
