"""The reproduction end to end on the smoke profile: both backends agree, results and report
are written, and a killed reproduction resumes without redoing finished cells."""

from __future__ import annotations

import csv
import dataclasses
import json
import os
import shutil
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from demoformer import backends
from demoformer.cli import main
from demoformer.errors import UserError
from demoformer.reproduce import run as run_module
from demoformer.reproduce.cells import Cell
from demoformer.reproduce.grid import dart_data, grid, pretrain_config, run_cell, run_pretrain
from demoformer.reproduce.profiles import build_config, plan
from demoformer.reproduce.results import columns
from demoformer.reproduce.run import reproduce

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


def _data_copy(small_data, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(small_data, data)
    return data


def _rows(out):
    with open(out / "results.csv") as f:
        return list(csv.DictReader(f))


def _rows_of_arms(out):
    """The rows of ``out``'s results that belong to the ``ARMS``."""
    return [r for r in _rows(out) if f"{r['init']}:{r['arch']}" in ARMS.split(",")]


def _cell_results(out):
    return {p: p.stat().st_mtime_ns for p in (out / "cells").rglob("eval.json")}


class _Done:
    """A unit already run: its ``_call`` result."""

    def __init__(self, result):
        self.result = result


class InProcess:
    """The local backend's executor, each unit run in this process as it is submitted: the
    same functions with the same arguments (``backends._call``), without starting workers
    (their start-up, importing torch and Meta-World, costs more than the smoke grid's units).
    The tests that compare a backend's results with ``local_run``'s compare them with these."""

    def __init__(self, *args):
        pass

    def submit(self, unit):
        return _Done(backends._call(unit.fn, unit.args))

    def wait_any(self, handles: list) -> list:
        return list(handles)

    def result(self, handle):
        return handle.result

    def close(self) -> None:
        pass


@pytest.fixture(scope="session")
def local_run(small_data, built_once):
    """The smoke reproduction, its units run in this process (``InProcess``); once a session
    (``built_once``: the pytest-xdist workers share it). Its output folder, and a copy of the
    data it read."""

    def build(tmp):
        with pytest.MonkeyPatch.context() as patch:
            patch.setattr(backends, "_executor", InProcess)
            reproduce(tmp / "out", smoke(_data_copy(small_data, tmp)), "smoke")

    tmp, _ = built_once("local-run", build)
    return tmp / "out", tmp / "data"


@pytest.mark.sim
def test_smoke_writes_results_and_report(local_run):
    out, _ = local_run
    rows = _rows(out)
    cells = [u for u in grid(build_config("smoke"), "d", "o") if "cells" in u.key]
    assert len(rows) == len(cells) == 6 * 2  # six arms x two values of K, one seed, one task
    assert tuple(rows[0]) == columns()
    assert {r["init"] for r in rows} == {"random", "multitask", "multitask-noft", "reptile"}
    assert {r["arch"] for r in rows} == {"transformer", "lstm", "mlp"}
    for r in rows:
        assert 0.0 <= float(r["ci_low"]) <= float(r["success_rate"]) <= float(r["ci_high"]) <= 1
        assert r["episodes"] == "2" and r["task"] == "pick-place-v3"
    for name in ("REPORT.md", "figure1.png", "figure2.png", "reproduce.json"):
        assert (out / name).stat().st_size > 0
    progress = json.loads((out / "reproduce.json").read_text())["progress"]
    assert len(progress) == len(cells) + 3  # each unit that ran: the cells, three pre-trainings
    assert progress[-1][1] == 1.0 and progress[-1][2] == progress[-1][0]
    report = (out / "REPORT.md").read_text()
    assert "demoformer" in report and "Paired differences" in report
    assert "Where episodes end" in report


def _no_workers(*args):
    raise AssertionError("a finished reproduction's re-run started workers")


@pytest.mark.sim
def test_rerun_skips_finished_cells(local_run, monkeypatch):
    out, data = local_run
    before, table = _cell_results(out), (out / "results.csv").read_bytes()
    monkeypatch.setattr(backends, "_executor", _no_workers)  # no unit is left to run
    reproduce(out, smoke(data), "smoke")
    assert _cell_results(out) == before
    assert (out / "results.csv").read_bytes() == table


@pytest.mark.sim
def test_ray_backend_gives_the_same_results_after_a_killed_worker(
    local_run, tmp_path, monkeypatch, one_ray_at_a_time
):
    ray = pytest.importorskip("ray")
    out, data = local_run
    marker = tmp_path / "killed"

    def grid_with_a_fault(*args):
        units = grid(*args)
        victim = next(u for u in units if u.fn is run_pretrain)
        run_dir = Path(pretrain_config(*victim.args).pretrain.out)
        victim.fn = KillOnce(victim.fn, marker, run_dir)
        return units

    monkeypatch.setattr(run_module, "grid", grid_with_a_fault)
    ray.cloudpickle.register_pickle_by_value(sys.modules[KillOnce.__module__])
    ray_out = reproduce(tmp_path / "ray", few_arms(data, backend="ray", workers=1), "smoke")
    assert marker.exists()  # the unit's first attempt ran, and its worker was killed
    assert _rows(ray_out) == _rows_of_arms(out)


class KillOnce:
    """A unit whose first attempt SIGKILLs its own worker process midway (once its run folder
    holds its metrics log), so that Ray retries it; later attempts just run it."""

    def __init__(self, fn, marker: Path, run_dir: Path):
        self.fn, self.marker, self.run_dir = fn, marker, run_dir

    def __call__(self, *args):
        if self.marker.exists():
            return self.fn(*args)
        self.marker.write_text(str(os.getpid()))
        threading.Thread(target=self._kill_when_started, daemon=True).start()
        self.fn(*args)
        os.kill(os.getpid(), signal.SIGKILL)  # had the unit ended first: killed at its end

    def _kill_when_started(self) -> None:
        while not (self.run_dir / "metrics.jsonl").exists():
            time.sleep(0.005)  # polls for the state; no fixed wait
        os.kill(os.getpid(), signal.SIGKILL)


@pytest.mark.sim
def test_killed_reproduction_resumes_without_redoing_cells(local_run, tmp_path, monkeypatch):
    out, data = local_run
    killed = tmp_path / "killed"
    cmd = [sys.executable, "-m", "demoformer.cli", "reproduce", "--profile", "smoke",
           "--out", str(killed), "--data", str(data), "--set", f"grid.arms={ARMS}",
           "--set", "parallel.workers=1"]  # fmt: skip
    proc = subprocess.Popen(cmd, stderr=subprocess.DEVNULL, start_new_session=True)
    deadline = time.time() + 180
    while time.time() < deadline and proc.poll() is None:
        if list((killed / "cells").rglob("eval.json")):
            break
        time.sleep(0.1)
    os.killpg(proc.pid, signal.SIGKILL)
    proc.wait()
    finished = _cell_results(killed)
    assert finished, "the reproduction was killed before any cell finished"
    monkeypatch.setattr(backends, "_executor", InProcess)  # (the killed one ran a worker)
    reproduce(killed, few_arms(data, workers=1), "smoke")  # one worker: the same results
    after = _cell_results(killed)
    assert all(after[p] == t for p, t in finished.items())  # finished cells were not redone
    assert _rows(killed) == _rows_of_arms(out)


def test_bad_profile_override_is_refused(tmp_path, capsys):
    with pytest.raises(UserError, match="unknown configuration key 'episodes'; did you mean"):
        build_config("quick", {"episodes": "3"})
    with pytest.raises(UserError, match="must be of type int"):
        build_config("quick", {"eval.episodes": "many"})
    with pytest.raises(UserError, match="unknown setting"):
        build_config("quick", {"grid.settings": "within-pusj"})
    with pytest.raises(UserError, match="unknown profile"):
        build_config("fast")
    argv = ["reproduce", "--out", str(tmp_path / "r"), "--set", "eval.episodes=many"]
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert "eval.episodes must be of type int" in err and len(err.splitlines()) == 1
    assert main([*argv[:3], "--set", "episodes"]) == 2
    assert "expected SECTION.FIELD=VALUE" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_action_noise_collects_and_pretrains_the_train_tasks_from_their_own_folder(
    tmp_path, monkeypatch
):
    calls = []

    def record(tasks, out, config, **options):
        calls.append((tasks, out, options.get("action_noise", config.action_noise)))

    monkeypatch.setattr(run_module, "collect", record)
    monkeypatch.setattr(run_module, "task_file", lambda data, task: tmp_path)  # all "present"
    config = smoke(tmp_path / "data", workers=1).override({"collect.action_noise": 0.2})
    dart = tmp_path / "out" / "data-dart-0.2"
    run_module.collect_grid_data(config, tmp_path / "data", str(dart), 1)
    p = plan(config)[0]
    assert [(Path(o), n) for _, o, n in calls] == [(tmp_path / "data", 0.0)] * 2 + [(dart, 0.2)]
    assert calls[2][0] == sorted(p.train) and set(calls[0][0]) == {*p.train, *p.validation}
    unit = pretrain_config(config, "d", str(tmp_path / "out"), p, "reptile", "mlp", 0).pretrain
    assert (unit.data, unit.train_data) == ("d", str(dart))
    clean = pretrain_config(smoke("d"), "d", "o", p, "reptile", "mlp", 0).pretrain
    assert clean.train_data == "" and dart_data(smoke("d"), "o") == ""
    old = dataclasses.asdict(smoke("d"))
    del old["collect"]["action_noise"], old["pretrain"]["train_data"]  # saved before they existed
    assert run_module._what(old) == run_module._what(dataclasses.asdict(smoke("d")))
    assert run_module._what(old) != run_module._what(dataclasses.asdict(config))


@pytest.mark.sim
def test_proxy_study_reads_every_pretrained_run_of_a_reproduction(
    local_run, tmp_path, run_as_script, monkeypatch
):
    out, _ = local_run
    script = Path(__file__).parents[2] / "studies" / "proxy.py"
    args = [str(out), str(tmp_path / "proxy"), "--k", "2", "--episodes", "2", "--workers", "1"]
    monkeypatch.setattr(backends, "_executor", InProcess)  # its units, in this process
    code, _, err = run_as_script(script, *args)
    assert code == 0, err
    report = json.loads((tmp_path / "proxy" / "proxy.json").read_text())
    runs = {(r["setting"], r["run"]): r for r in report["runs"]}
    pretrained = sorted(out.glob("pretrain/*/*/seed*/model.safetensors"))
    initialisations = [
        p for p in pretrained if p.parts[-3].split("-")[0] in ("multitask", "reptile")
    ]
    assert len(runs) == len(initialisations) > 0
    for path in initialisations:
        run = runs[path.parts[-4], f"{path.parts[-3]}/{path.parts[-2]}"]
        done = [json.loads(x) for x in (path.parent / "metrics.jsonl").read_text().splitlines()]
        assert run["val_loss"] == done[-1]["best_val_loss"]
        assert (6 * run["val_success"]).is_integer()  # 3 validation tasks x 2 episodes
    assert report["correlations"][-1]["runs"] == len(runs)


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
