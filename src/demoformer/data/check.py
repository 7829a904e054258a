"""``demoformer info --check``: every demonstration of a dataset folder read and checked as
``demoformer import`` checks an episode (shapes, floating-point dtypes, finite values, actions in
[-1, 1], 1 to 500 steps, seeds outside the evaluation range and unique in their file), and each
file's schema version, task and recorded lengths; every problem names its file and
demonstration."""

from __future__ import annotations

import sys
from pathlib import Path

import h5py

from demoformer.data.imports import check_episode, check_episodes, read_hdf5
from demoformer.data.store import SCHEMA_VERSION, TASK_SUFFIX, decode_attr
from demoformer.errors import UserError


def _file_problems(path: Path) -> list[str]:
    """What the file's own attributes get wrong: schema version, task name, recorded lengths
    and seeds."""
    with h5py.File(path, "r") as f:
        version, task = (decode_attr(f.attrs.get(k)) for k in ("schema_version", "task"))
        problems = [] if version == SCHEMA_VERSION else [f"schema version {version}"]
        if task != path.name.removesuffix(TASK_SUFFIX):
            problems.append(f"names task {task!r}, not the file's")
        for name in sorted(f.keys()):
            group = f[name]
            if "seed" not in group.attrs:
                problems.append(f"episode {name}: no seed attribute")
            if "obs" in group and group.attrs.get("length") != len(group["obs"]):
                problems.append(f"episode {name}: length attribute {group.attrs.get('length')}"
                                f" but {len(group['obs'])} steps")  # fmt: skip
    return problems


def check_task_file(path: Path) -> tuple[int, list[str]]:
    """The number of demonstrations in the task file ``path`` and its problems, one line each."""
    try:
        episodes = read_hdf5(path)
        problems = _file_problems(path)
    except (UserError, OSError) as err:
        return 0, [str(err)]
    task = path.name.removesuffix(TASK_SUFFIX)
    for i, episode in enumerate(episodes):
        try:
            check_episode(episode, task, i)
        except UserError as err:
            problems.append(str(err))
    if not problems:
        try:
            check_episodes(episodes, task)
        except UserError as err:
            problems.append(str(err))
    return len(episodes), [f"{path}: {p}" for p in problems]


def check_dataset(data_dir: Path | str) -> None:
    """Check every task file of ``data_dir``: print each problem on stderr and end with a
    ``UserError`` counting them, or print how many demonstrations were checked."""
    data_dir = Path(data_dir)
    paths = sorted(data_dir.glob(f"*{TASK_SUFFIX}"))
    if not paths:
        raise UserError(f"{data_dir}: no task files (*{TASK_SUFFIX}) in this folder")
    demos, problems = 0, []
    for path in paths:
        count, found = check_task_file(path)
        demos, problems = demos + count, problems + found
    for problem in problems:
        print(f"demoformer: check: {problem}", file=sys.stderr)
    if problems:
        raise UserError(f"{data_dir}: {len(problems)} problems found (listed above)")
    print(f"checked {demos} demonstrations of {len(paths)} tasks in {data_dir}: all sound")
