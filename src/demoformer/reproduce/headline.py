"""The README's headline: a reproduction's summary table with readable labels, written between
the markers ``<!-- results:begin -->`` and ``<!-- results:end -->`` of a Markdown file
(``demoformer report RESULTS --readme README.md``), so that no figure there is copied by hand."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from demoformer.errors import UserError
from demoformer.io.atomic import read_json, write_bytes_atomic
from demoformer.reproduce.report import mean_std, pivot
from demoformer.reproduce.results import (
    INIT_LABELS,
    META_FILE,
    SETTING_TITLES,
    aggregate,
    load_results,
    policy_labels,
)

BEGIN, END = "<!-- results:begin -->", "<!-- results:end -->"
FROM_SCRATCH = "Behaviour cloning (from scratch)"
"""The label of the MLP from a random initialisation: per-task behaviour cloning."""


def _init_label(init: str, arch: str) -> str:
    if (init, arch) == ("random", "mlp"):
        return FROM_SCRATCH
    return INIT_LABELS.get(init, init)


def headline(rows: list[dict[str, Any]], max_steps: int | None = None) -> str:
    """The summary table of ``rows`` (success %, mean ± std over seeds of the mean over a
    setting's test tasks, one column per K) with its caption: seeds, tasks, episodes and their
    ``max_steps`` where known."""
    cells = aggregate(rows)
    labels = policy_labels()
    labelled = [{**c, "setting": SETTING_TITLES.get(c["setting"], c["setting"]),
                 "initialisation": _init_label(c["init"], c["arch"]),
                 "arch": labels.get(c["arch"], c["arch"])} for c in cells]  # fmt: skip
    table = pivot(labelled, ("setting", "initialisation", "arch"), mean_std)
    seeds = sorted({c["n_seeds"] for c in cells})
    tasks = sorted(
        {len({r["task"] for r in rows if r["setting"] == s}) for s in {c["setting"] for c in cells}}
    )
    episodes = sorted({r["episodes"] for r in rows})
    caption = (
        f"Success rate (%), mean ± standard deviation over {_span(seeds)} seeds of the mean over "
        f"a setting's {_span(tasks)} test tasks, {_span(episodes)} episodes"
        + (f" of at most {max_steps} steps" if max_steps else "")
        + " a cell:"
    )
    return f"{caption}\n\n{table}"


def _span(values: list[int]) -> str:
    """``[2]`` -> "2", ``[2, 5]`` -> "2-5"."""
    return str(values[0]) if len(values) == 1 else f"{values[0]}-{values[-1]}"


def readme_parts(path: Path) -> tuple[str, str]:
    """The Markdown file ``path`` up to and including its begin marker, and from its end
    marker on; a one-line error if it cannot be read or lacks the markers."""
    try:
        text = Path(path).read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as e:
        raise UserError(f"{path}: cannot read ({e})") from e
    begin, end = text.find(BEGIN), text.find(END)
    if begin < 0 or end < begin:
        raise UserError(f"{path}: no {BEGIN} ... {END} markers to write the headline between")
    return text[: begin + len(BEGIN)], text[end:]


def update_readme(path: Path, results: Path) -> Path:
    """Replace what lies between the markers of the Markdown file ``path`` by the headline of the
    results folder ``results``, atomically; the rest of the file is kept byte for byte."""
    before, after = readme_parts(path)
    meta = Path(results) / META_FILE
    max_steps = (
        read_json(meta).get("config", {}).get("eval", {}).get("max_steps")
        if meta.exists()
        else None
    )
    table = headline(load_results(results), max_steps)
    write_bytes_atomic(path, f"{before}\n{table}\n{after}".encode())
    return Path(path)
