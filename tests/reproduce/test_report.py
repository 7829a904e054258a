"""The report: loading results.csv, aggregation over tasks and seeds, figures and REPORT.md.

Standard deviations are over seeds, population form (ddof=0, numpy's default), as in report.py.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np
import pytest
from matplotlib.image import imread

from demoformer.errors import UserError
from demoformer.reproduce.figures import figure1
from demoformer.reproduce.report import ML_NOTE, write_report
from demoformer.reproduce.results import aggregate, columns, load_results

COMMAND = "demoformer reproduce --profile quick --out results/quick"
TASKS = ("pick-place-v3", "pick-place-wall-v3")
ARMS = {
    ("random", "transformer"): 0.1,
    ("multitask", "transformer"): 0.3,
    ("multitask-noft", "transformer"): 0.2,
    ("reptile", "transformer"): 0.5,
    ("reptile", "lstm"): 0.3,
}
SETTING_OFFSET = {"within-push": 0.2, "reach-to-pick-place": 0.0}


def _row(
    setting="reach-to-pick-place",
    init="reptile",
    arch="transformer",
    k=1,
    seed=0,
    task="pick-place-v3",
    success=0.5,
    episodes=20,
) -> dict:
    """One results.csv row (the interval and return are not used by the report)."""
    return {
        "setting": setting,
        "init": init,
        "arch": arch,
        "k": k,
        "seed": seed,
        "task": task,
        "success_rate": success,
        "ci_low": max(0.0, success - 0.2),
        "ci_high": min(1.0, success + 0.2),
        "mean_return": 1000 * success,
        "episodes": episodes,
    }


def _synthetic_rows() -> list[dict]:
    """2 settings x 5 arms x K in {1, 5} x 2 seeds x 2 tasks; success = arm base + setting offset
    + 0.2 at K=5 + 0.1 per seed + 0.1 per task index, capped at 1."""
    rows = []
    for setting, offset in SETTING_OFFSET.items():
        for (init, arch), base in ARMS.items():
            for k in (1, 5):
                for seed in (0, 1):
                    for t, task in enumerate(TASKS):
                        value = min(1.0, base + offset + 0.2 * (k == 5) + 0.1 * seed + 0.1 * t)
                        rows.append(_row(setting, init, arch, k, seed, task, round(value, 6)))
    return rows


def _write_csv(directory: Path, rows: list[dict]) -> None:
    """Write ``rows`` as ``directory/results.csv``, header in the reproduce order."""
    with open(directory / "results.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=columns())
        writer.writeheader()
        writer.writerows(rows)


def _assert_png(path: Path) -> None:
    """A small, valid, non-blank PNG."""
    assert path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert path.stat().st_size < 200_000
    assert float(np.std(imread(path))) > 0


def test_aggregate_mean_over_tasks_then_mean_and_population_std_over_seeds():
    rows = [
        _row(seed=0, task="a", success=0.2),
        _row(seed=0, task="b", success=0.4),  # seed 0: mean over tasks 0.3
        _row(seed=1, task="a", success=0.6),
        _row(seed=1, task="b", success=1.0),  # seed 1: 0.8
        _row(seed=2, task="a", success=0.7, episodes=10),  # seed 2: 0.7
        _row(k=5, seed=0, task="a", success=1.0),
    ]
    cells = aggregate(rows)
    assert [(c["k"], c["n_seeds"]) for c in cells] == [(1, 3), (5, 1)]
    cell = cells[0]
    assert cell["seed_means"] == pytest.approx([0.3, 0.8, 0.7])
    assert cell["mean"] == pytest.approx(0.6)
    # ddof=0: sqrt(((0.3-0.6)^2 + (0.8-0.6)^2 + (0.7-0.6)^2) / 3) = sqrt(0.14 / 3)
    assert cell["std"] == pytest.approx(np.sqrt(0.14 / 3))
    assert cell["episodes"] == 20 + 20 + 20 + 20 + 10
    assert cells[1]["mean"] == 1.0 and cells[1]["std"] == 0.0


def test_load_results_converts_numbers(tmp_path):
    _write_csv(tmp_path, [_row(k=5, seed=3, success=0.25)])
    (row,) = load_results(tmp_path)
    assert (row["k"], row["seed"], row["episodes"]) == (5, 3, 20)
    assert isinstance(row["k"], int) and row["success_rate"] == 0.25
    assert row["task"] == "pick-place-v3"


def _csv(cells: str, *more: str) -> str:
    """A results.csv of one row: the cell and its first metric columns, the later metric
    columns empty, 20 episodes, then ``more`` fields."""
    empty = len(columns()) - len(cells.split(",")) - 1
    return ",".join(columns()) + "\n" + ",".join([cells, *[""] * empty, "20", *more]) + "\n"


@pytest.mark.parametrize(
    "text, problem",
    [
        (None, "cannot read"),
        ("", "missing column"),
        ("setting,init,arch,k\nwithin-push,reptile,transformer,1\n", "missing column"),
        (_csv("within-push,reptile,transformer,one,0,t,0.5,0,1,0"), "line 2"),
        (_csv("within-push,reptile,transformer,1,0,t,1.5,0,1,0"), "[0, 1]"),
        (",".join(columns()) + "\nwithin-push,reptile,transformer,1,0,t\n", "wrong number"),
        (_csv("within-push,reptile,transformer,1,0,t,0.5,0,1,0", "9"), "wrong"),
    ],
)
def test_malformed_results_raise_user_error(tmp_path, text, problem):
    if text is not None:
        (tmp_path / "results.csv").write_text(text)
    with pytest.raises(UserError) as info:
        load_results(tmp_path)
    message = str(info.value)
    assert "results.csv" in message and problem in message and "\n" not in message


def test_write_report(tmp_path):
    _write_csv(tmp_path, _synthetic_rows())
    meta = {
        "command": COMMAND,
        "profile_name": "quick",
        "config": {"k_values": [1, 5]},
        "backend": "local",
        "wall_time_s": 1234.5,
        "started": "2025-01-01T00:00:00",
        "finished": "2025-01-01T00:20:34",
        "versions": {"demoformer": "0.1.0", "torch": "2.13.0"},
    }
    (tmp_path / "reproduce.json").write_text(json.dumps(meta))
    report = write_report(tmp_path)
    assert report == tmp_path / "REPORT.md"
    _assert_png(tmp_path / "figure1.png")
    _assert_png(tmp_path / "figure2.png")
    text = report.read_text()
    assert f"`{COMMAND}`" in text and "`quick`" in text and '"k_values"' in text
    assert "Backend: local" in text and "torch 2.13.0" in text and "20.6 min" in text
    assert "![Figure 1](figure1.png)" in text and "![Figure 2](figure2.png)" in text
    # Reach -> Pick-Place, Reptile transformer: K=1 seeds 0.55, 0.65; K=5 seeds 0.75, 0.85.
    assert "| reach-to-pick-place | reptile | transformer | 60.0 ± 5.0 | 80.0 ± 5.0 |" in text
    assert "| reach-to-pick-place | pick-place-v3 | reptile | transformer | 55.0 | 75.0 |" in text
    assert text.index("| within-push |") < text.index("| reach-to-pick-place |")
    untested = "(no per-episode records to pair: the difference is untested)."
    assert (
        "At K=1, Reptile Transformer reaches 60.0 ± 5.0%, above Random init Transformer at "
        f"20.0 ± 5.0% {untested}" in text
    )
    assert (
        f"At K=1, Reptile Transformer reaches 60.0 ± 5.0%, above Reptile LSTM at 40.0 ± 5.0% "
        f"{untested}" in text
    )
    assert "The best mean success is 80.0% (Reptile Transformer, K=5)." in text
    # Within Push (+0.2): pick-place-wall-v3 reaches 1.0 on both seeds at K=5, for Reptile only.
    assert "1 (task, init, arch, K) cell(s) reach 100% on every seed." in text
    assert (
        "The smallest K with 100% on a task is 5 (pick-place-wall-v3, Reptile Transformer)." in text
    )
    assert "0 (task, init, arch, K) cell(s) reach 100% on every seed." in text
    assert ML_NOTE not in text
    names = sorted(p.name for p in tmp_path.iterdir())
    assert names == ["REPORT.md", "figure1.png", "figure2.png", "reproduce.json", "results.csv"]


def test_report_without_metadata_or_lstm_on_ml10(tmp_path):
    rows = [
        _row("ml10", k=k, seed=s, task=t, success=0.5)
        for k in (1, 3)
        for s in (0, 1)
        for t in TASKS
    ]
    _write_csv(tmp_path, rows)
    text = write_report(tmp_path).read_text()
    assert "No `reproduce.json` was found" in text
    assert ML_NOTE in text and "| ml10 | reptile | transformer | 50.0 ± 0.0 | 50.0 ± 0.0 |" in text
    assert "At K=1, Reptile Transformer" not in text  # no random-init or LSTM arm to compare with
    _assert_png(tmp_path / "figure1.png")


def test_empty_results_draw_no_data(tmp_path):
    _write_csv(tmp_path, [])
    assert "no results rows" in write_report(tmp_path).read_text()
    figure1([], tmp_path / "empty.png")
    _assert_png(tmp_path / "empty.png")
    figure1([_row(init="random")], tmp_path / "no-reptile.png")  # a setting, but no arm to draw
    _assert_png(tmp_path / "no-reptile.png")


def test_report_writes_the_labelled_headline_between_the_readme_markers(tmp_path, capsys):
    from demoformer.cli import main
    from demoformer.reproduce.headline import BEGIN, END

    _write_csv(tmp_path, _synthetic_rows())
    readme = tmp_path / "README.md"
    readme.write_text(f"# Title\n\nBefore.\n\n{BEGIN}\nan old table\n{END}\n\nAfter.\n")
    assert main(["report", str(tmp_path), "--readme", str(readme)]) == 0
    text = readme.read_text()
    assert text.startswith(f"# Title\n\nBefore.\n\n{BEGIN}\n") and text.endswith(
        f"{END}\n\nAfter.\n"
    )
    assert "an old table" not in text
    assert "over 2 seeds of the mean over a setting's 2 test tasks, 20 episodes a cell:" in text
    # Reptile Transformer, Reach -> Pick-Place, K = 1: seeds 0.5/0.6 and 0.6/0.7 -> 60.0 ± 5.0
    assert "| Reach → Pick-Place | Reptile | Transformer | 60.0 ± 5.0 | 80.0 ± 5.0 |" in text
    assert text.count("\n| ") == 2 + 2 * len(ARMS)  # header, rule, a row per setting and arm
    # a file without the markers: a one-line error, exit 2, nothing written
    (tmp_path / "REPORT.md").unlink()
    readme.write_text("no markers\n")
    capsys.readouterr()
    assert main(["report", str(tmp_path), "--readme", str(readme)]) == 2
    assert "no <!-- results:begin -->" in capsys.readouterr().err
    assert readme.read_text() == "no markers\n" and not (tmp_path / "REPORT.md").exists()
