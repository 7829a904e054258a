"""The reproduction report: ``results.csv`` to figures, tables and ``REPORT.md``."""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path
from typing import Any

from demoformer.errors import UserError
from demoformer.io.atomic import write_bytes_atomic
from demoformer.reproduce.comparisons import (
    Episodes,
    failure_table,
    load_episodes,
    paired,
    paired_table,
    verdict,
)
from demoformer.reproduce.figures import figure1, figure2, learning_curves
from demoformer.reproduce.results import (
    CELL,
    META_FILE,
    SETTING_TITLES,
    aggregate,
    arm_label,
    load_results,
    per_task,
    report_columns,
)

ML_NOTE = (
    "ML10/ML45 here borrow Meta-World's task lists only: observations stay goal-observable and "
    "adaptation is from demonstrations, which is not Meta-World's meta-RL protocol."
)
PAPER_CLAIMS = (
    "The paper reports that Reptile initialisation beats random initialisation and multi-task "
    "pre-training (most at small K), that the transformer beats the LSTM, and 100% success on "
    "a new task with fewer than 15 demonstrations. Here (an arm is ahead only where the 95% "
    "interval of the paired difference excludes zero):"
)
REPORT_TEMPLATE = """\
# Reproduction: Transformer-based Meta-Imitation Learning for Robotic Manipulation

## Run

{run}
## Figures

![Figure 1](figure1.png)

![Figure 2](figure2.png)

{curves}{tables}{comparisons}
## What it shows

{findings}
"""


CURVES = "![Validation loss during pre-training](learning_curves.png)\n\n"
PAIRED = """
## Paired differences of success (same tasks, seeds and evaluation episodes)

A − B in percentage points over the episodes both arms ran; the interval is a 95% bootstrap
over those paired episodes, and "A > B" is claimed only when it excludes zero.

{table}
"""
FAILURES = """
## Where episodes end (share of episodes, over seeds)

A failed episode is counted in the first phase it never completed: *reach* (never near the
object), *grasp* (never grasped it, by Meta-World's `grasp_success`), *lift* (pick-place tasks:
the object never rose 3 cm), *place* (grasped, and lifted where needed, but never at the target).

{table}
"""


def comparisons(episodes: Episodes) -> str:
    """The paired-difference and failure-phase sections, from the cells' episodes."""
    pairs, failures = paired_table(episodes), failure_table(episodes)
    return (PAIRED.format(table=pairs) if pairs else "") + (
        FAILURES.format(table=failures) if failures else ""
    )


def _pct(value: float) -> str:
    """A success rate as a percentage with one decimal."""
    return f"{100 * value:.1f}"


def mean_std(cell: dict[str, Any]) -> str:
    """A cell's "mean ± std" success in %."""
    return f"{_pct(cell['mean'])} ± {_pct(cell['std'])}"


def pivot(cells: list[dict[str, Any]], keys: tuple[str, ...], fmt: Callable) -> str:
    """A table with one row per distinct ``keys`` value and one column per K."""
    ks = sorted({c["k"] for c in cells})
    rows: dict[tuple, dict[int, str]] = {}
    for c in cells:
        rows.setdefault(tuple(c[key] for key in keys), {})[c["k"]] = fmt(c)
    body = [[*key, *(by_k.get(k, "–") for k in ks)] for key, by_k in rows.items()]
    lines = [[*keys, *(f"K={k}" for k in ks)], ["---"] * (len(keys) + len(ks)), *body]
    return "\n".join("| " + " | ".join(line) + " |" for line in lines)


def markdown_tables(rows: list[dict[str, Any]]) -> str:
    """A summary table (mean ± std over seeds, %) and a per-task table (mean over seeds, %)."""
    summary = pivot(aggregate(rows), ("setting", "init", "arch"), mean_std)
    tasks = pivot(per_task(rows), ("setting", "task", "init", "arch"), lambda c: _pct(c["mean"]))
    extra = "".join(
        f"\n## {column}: mean ± std (ddof=0) over seeds of the mean over test tasks\n\n"
        + pivot(aggregate(rows, column), ("setting", "init", "arch"),
                 lambda c: f"{c['mean']:.3g} ± {c['std']:.3g}") + "\n"
        for column in report_columns()
    )  # fmt: skip
    return (
        "## Success rate (%): mean ± std (ddof=0) over seeds of the mean over test tasks\n\n"
        f"{summary}\n\n## Success rate (%) per test task: mean over seeds\n\n{tasks}\n{extra}"
    )


VERDICTS = {"A > B": "so Reptile Transformer is ahead", "A < B": "so Reptile Transformer is "
            "behind", "no difference": "within noise"}  # fmt: skip
"""How a finding words a paired verdict on Reptile Transformer against the other arm."""


def _compare(
    cells: dict[tuple, dict], episodes: Episodes, setting: str, other: tuple[str, str], k: int
) -> str | None:
    """A sentence comparing Reptile Transformer with ``other`` at K, or None if either is absent:
    with per-episode records, their paired difference and whether its 95% interval excludes
    zero (only then is one arm said to be ahead); without, the means only, said to be untested."""
    reptile = ("reptile", "transformer")
    a, b = cells.get((setting, *reptile, k)), cells.get((setting, *other, k))
    if a is None or b is None:
        return None
    start = f"At K={k}, Reptile Transformer reaches {mean_std(a)}%"
    d = paired(episodes, setting, reptile, other, k)
    if d is None:
        verb = (
            "above" if a["mean"] > b["mean"] else "below" if a["mean"] < b["mean"] else "equal to"
        )
        return (f"{start}, {verb} {arm_label(*other)} at {mean_std(b)}% (no per-episode "
                "records to pair: the difference is untested).")  # fmt: skip
    return (
        f"{start} and {arm_label(*other)} {mean_std(b)}%: paired difference "
        f"{100 * d['mean']:+.1f} points [{100 * d['low']:+.1f}, {100 * d['high']:+.1f}] over "
        f"{d['n']} episodes, {VERDICTS[verdict(d)]}."
    )


def findings(rows: list[dict[str, Any]], episodes: Episodes | None = None) -> str:
    """Facts computed from the results (and the cells' episodes, to test differences), per
    setting, to set against the paper's claims."""
    episodes = episodes or {}
    cells = {tuple(c[key] for key in CELL): c for c in aggregate(rows)}
    tasks = per_task(rows)
    out = [PAPER_CLAIMS if cells else "There are no results rows.", ""]
    for setting in dict.fromkeys(s for s, *_ in cells):
        ks = sorted({k for s, _, _, k in cells if s == setting})
        few = [k for k in (1, 5) if k in ks] or ks[:1]
        lines = [_compare(cells, episodes, setting, arm, k)
                 for arm in (("random", "transformer"), ("multitask", "transformer"))
                 for k in few]  # fmt: skip
        lines.append(_compare(cells, episodes, setting, ("reptile", "lstm"), ks[0]))
        best = max((c for c in cells.values() if c["setting"] == setting), key=lambda c: c["mean"])
        arm = arm_label(best["init"], best["arch"])
        lines.append(f"The best mean success is {_pct(best['mean'])}% ({arm}, K={best['k']}).")
        perfect = [c for c in tasks if c["setting"] == setting and c["mean"] == 1.0]
        lines.append(f"{len(perfect)} (task, init, arch, K) cell(s) reach 100% on every seed.")
        if perfect:
            c = min(perfect, key=lambda c: c["k"])
            arm = arm_label(c["init"], c["arch"])
            lines.append(f"The smallest K with 100% on a task is {c['k']} ({c['task']}, {arm}).")
        out += [f"**{SETTING_TITLES.get(setting, setting)}**", ""]
        out += [f"- {line}" for line in lines if line] + [""]
        if setting in ("ml10", "ml45") and ML_NOTE not in out:
            out += [ML_NOTE, ""]
    return "\n".join(out)


def _run_section(directory: Path) -> str:
    """The run's command, profile, backend, versions and wall time, from reproduce.json."""
    path = directory / META_FILE
    if not path.exists():
        return f"No `{META_FILE}` was found: the command, profile, versions and time are unknown.\n"
    try:
        meta = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise UserError(f"{path}: malformed JSON ({e})") from e
    wall = meta.get("wall_time_s")
    versions = ", ".join(f"{k} {v}" for k, v in (meta.get("versions") or {}).items())
    lines = [
        f"- Command: `{meta.get('command', 'unknown')}`",
        f"- Profile: `{meta.get('profile_name', 'unknown')}`",
        f"- Backend: {meta.get('backend', 'unknown')}",
        f"- Versions: {versions or 'unknown'}",
        f"- Wall time: {f'{wall / 60:.1f} min' if wall is not None else 'unknown'}",
        f"- Started: {meta.get('started') or 'unknown'}; finished: "
        f"{meta.get('finished') or 'not recorded (the run may not have finished)'}",
    ]
    for part in meta.get("merged_from") or []:
        minutes = f"{part['wall_time_s'] / 60:.1f} min" if part.get("wall_time_s") else "unknown"
        lines.append(f"- Merged from `{part.get('folder')}`: `{part.get('command')}`, {minutes}")
    sizes = json.dumps(meta.get("config", {}), indent=2, sort_keys=True)
    return "\n".join(lines) + f"\n\nResolved configuration:\n\n```json\n{sizes}\n```\n"


def write_report(directory: str | Path) -> Path:
    """Write figure1.png, figure2.png, learning_curves.png (when pre-training runs logged
    validation losses) and REPORT.md into ``directory``; return REPORT.md's path."""
    directory = Path(directory)
    rows, run = load_results(directory), _run_section(directory)
    episodes = load_episodes(directory, rows)
    figure1(rows, directory / "figure1.png")
    figure2(rows, directory / "figure2.png")
    curves = CURVES if learning_curves(directory, directory / "learning_curves.png") else ""
    text = REPORT_TEMPLATE.format(run=run, curves=curves, tables=markdown_tables(rows),
                                  comparisons=comparisons(episodes),
                                  findings=findings(rows, episodes))  # fmt: skip
    path = directory / "REPORT.md"
    write_bytes_atomic(path, text.encode("utf-8"))
    return path
