"""Runs combined: ``demoformer report OUT --merge A B`` makes reproductions run one setting a
folder into one report, with episodes still paired and learning curves kept (mismatched runs
are refused); ``studies/compare_runs.py A B`` pairs two reproductions' episodes arm by arm."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from demoformer.cli import main
from demoformer.reproduce.merge import merge_runs
from demoformer.reproduce.results import cell_dir, columns, load_results, write_results

ARMS = (("reptile", "transformer", 18), ("multitask", "transformer", 10))
CONFIG = {"grid": {"settings": "", "data": ""}, "pretrain": {"steps": 2000},
          "parallel": {"workers": 2}}  # fmt: skip


def _run(folder: Path, setting: str, minutes: float, won: dict | None = None, **changes) -> Path:
    """A finished reproduction of one setting: two arms' cells (K = 5, seed 0, one task, 20
    episodes, the first ones won as in ARMS, or as ``won`` says per init), each with its
    eval.json, one pre-training's validation log, and its reproduce.json (with ``changes``
    applied to the configuration's pretrain)."""
    rows = []
    for init, arch, wins in ARMS:
        wins = (won or {}).get(init, wins)
        cell = cell_dir(folder, setting, init, arch, 5, 0, "pick-place-v3")
        cell.mkdir(parents=True)
        episodes = [{"episode": i, "success": i < wins, "phase": "success" if i < wins else
                     "grasp"} for i in range(20)]  # fmt: skip
        (cell / "eval.json").write_text(json.dumps({"per_episode": episodes}))
        values = dict(
            setting=setting,
            init=init,
            arch=arch,
            k=5,
            seed=0,
            task="pick-place-v3",
            success_rate=wins / 20,
            ci_low=0.0,
            ci_high=1.0,
            mean_return=0.0,
            episodes=20,
        )
        rows.append(dict.fromkeys(columns()) | values)  # metrics not measured here: empty
    write_results(folder / "results.csv", rows)
    log = folder / "pretrain" / setting / "reptile-transformer" / "seed0" / "metrics.jsonl"
    log.parent.mkdir(parents=True)
    log.write_text("".join(json.dumps({"step": s, "val_loss": 1 / s}) + "\n" for s in (5, 10)))
    config = json.loads(json.dumps(CONFIG))
    config["grid"]["settings"], config["grid"]["data"] = setting, str(folder / "data")
    config["pretrain"] |= changes
    meta = {"command": f"demoformer reproduce --out {folder}", "config": config,
            "profile_name": "cpu", "wall_time_s": 60 * minutes, "core_busy_fraction": 0.99,
            "started": f"2026-12-16T0{int(minutes)}:00:00+00:00",
            "finished": f"2026-12-16T1{int(minutes)}:00:00+00:00"}  # fmt: skip
    (folder / "reproduce.json").write_text(json.dumps(meta))
    return folder


def test_merge_unites_the_settings_with_their_episodes_and_curves(tmp_path) -> None:
    a = _run(tmp_path / "a", "within-push", 2)
    b = _run(tmp_path / "b", "push-to-pick-place", 3)
    stray = tmp_path / "b" / "pretrain" / "within-push" / "reptile-lstm" / "seed0"
    stray.mkdir(parents=True)  # a pre-training of a setting that b has no cells of stays out
    (stray / "metrics.jsonl").write_text('{"step": 5, "val_loss": 1.0}\n')
    out = tmp_path / "merged"
    report = merge_runs(out, [a, b]).read_text()
    rows = load_results(out)
    assert sorted({r["setting"] for r in rows}) == ["push-to-pick-place", "within-push"]
    assert rows == sorted(load_results(a) + load_results(b), key=lambda r: r["setting"])
    assert report.count("| Reptile Transformer | Multi-Task Transformer | +40.0 |") == 2
    logs = sorted(p.relative_to(out).parts[1] for p in out.glob("pretrain/*/*/*/metrics.jsonl"))
    assert logs == ["push-to-pick-place", "within-push"]
    assert report.count("over 20 episodes, so Reptile Transformer is ahead.") == 2
    assert (out / "learning_curves.png").exists() and (out / "figure1.png").exists()
    assert not list(out.rglob("*.safetensors"))
    meta = json.loads((out / "reproduce.json").read_text())
    assert meta["config"]["grid"]["settings"] == ["within-push", "push-to-pick-place"]
    assert meta["wall_time_s"] == pytest.approx(300.0) and "core_busy_fraction" not in meta
    assert [m["folder"] for m in meta["merged_from"]] == [str(a), str(b)]
    assert meta["command"].startswith(f"demoformer report {out} --merge {a} {b}")
    assert "- Merged from `" in report and "Wall time: 5.0 min" in report
    before = (out / "results.csv").read_bytes()
    merge_runs(out, [a, b])  # merging again into the same folder replaces the earlier merge
    assert (out / "results.csv").read_bytes() == before


def test_merge_refuses_runs_that_cannot_be_one_report(tmp_path, capsys) -> None:
    a = _run(tmp_path / "a", "within-push", 2)
    same = _run(tmp_path / "same", "within-push", 2)
    other = _run(tmp_path / "other", "push-to-pick-place", 2, steps=8000)
    cases = {
        (str(a), str(same)): "both hold the cell ('within-push', 'multitask'",
        (str(a), str(other)): "ran other configurations: pretrain.steps (2000 vs 8000)",
        (str(a),): "at least two run folders",
        (str(a), str(tmp_path / "missing")): "reproduce.json: not found",
    }
    for folders, problem in cases.items():
        assert main(["report", str(tmp_path / "out"), "--merge", *folders]) == 2
        err = capsys.readouterr().err.strip()
        assert problem in err and "\n" not in err, err
    assert main(["report", str(a), "--merge", str(a), str(same)]) == 2
    assert "is one of the folders to merge" in capsys.readouterr().err
    assert main(["report", str(same), "--merge", str(a), str(other)]) == 2
    assert "holds a reproduction, not a merge" in capsys.readouterr().err


def test_compare_runs_pairs_each_arm_over_the_episodes_both_ran(tmp_path, run_as_script) -> None:
    a = _run(tmp_path / "a", "push-to-pick-place", 2, won={"reptile": 10})
    b = _run(tmp_path / "b", "push-to-pick-place", 2, won={"reptile": 20}, steps=8000)
    script = Path(__file__).parents[2] / "studies" / "compare_runs.py"
    code, out, err = run_as_script(script, str(a), str(b), "--json", str(tmp_path / "c.json"))
    assert code == 0, err
    line = "| push-to-pick-place | Reptile Transformer | 5 | 50.0 ± 0.0 | 100.0 ± 0.0 | +50.0 ["
    assert line in out
    rows = {r["init"]: r for r in json.loads((tmp_path / "c.json").read_text())["rows"]}
    untouched = rows["multitask"]  # the same episodes won in both: exactly +0.0
    assert [untouched[k] for k in ("mean", "low", "high", "n")] == [0.0, 0.0, 0.0, 20]
    assert rows["reptile"]["n"] == 20 and rows["reptile"]["low"] > 0
    assert json.loads(out.splitlines()[-1]) == {"cells": 2, "ahead": 1, "behind": 0}
    bad = subprocess.run([sys.executable, str(script), str(a), str(tmp_path / "none")],
                         capture_output=True, text=True)  # fmt: skip
    assert bad.returncode == 2 and bad.stderr.count("\n") == 1 and "results.csv" in bad.stderr
