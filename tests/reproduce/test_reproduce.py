"""The reproduction end to end on the smoke profile: results and report are written, a re-run
redoes nothing, configuration mistakes are refused, and the proxy study reads its runs."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import pytest

from demoformer import backends
from demoformer.cli import main
from demoformer.errors import UserError
from demoformer.reproduce import run as run_module
from demoformer.reproduce.grid import dart_data, grid, pretrain_config
from demoformer.reproduce.profiles import build_config, plan
from demoformer.reproduce.results import columns
from demoformer.reproduce.run import reproduce

from .smoke_runs import cell_results, read_rows, smoke


@pytest.mark.sim
def test_smoke_writes_results_and_report(local_run):
    out, _ = local_run
    rows = read_rows(out)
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
    before, table = cell_results(out), (out / "results.csv").read_bytes()
    monkeypatch.setattr(backends, "_executor", _no_workers)  # no unit is left to run
    reproduce(out, smoke(data), "smoke")
    assert cell_results(out) == before
    assert (out / "results.csv").read_bytes() == table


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
    local_run, tmp_path, run_as_script
):
    out, _ = local_run
    script = Path(__file__).parents[2] / "studies" / "proxy.py"
    args = [str(out), str(tmp_path / "proxy"), "--k", "2", "--episodes", "2", "--workers", "1"]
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
