"""The demonstration store: one self-describing HDF5 file per task (written atomically), read
lazily per task, and the observation statistics that normalise a policy's inputs."""

from __future__ import annotations

import json
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import h5py
import numpy as np

from demoformer.envs.catalog import ACTION_DIM, CATEGORY_OF, OBS_DIM
from demoformer.errors import UserError
from demoformer.io.atomic import atomic_path
from demoformer.io.platform import package_versions

SCHEMA_VERSION = 1
TASK_SUFFIX = ".hdf5"


@dataclass
class Demo:
    """One successful expert demonstration of a task: observations, actions, rewards, seed."""

    obs: np.ndarray
    actions: np.ndarray
    rewards: np.ndarray
    seed: int
    task: str

    @property
    def length(self) -> int:
        """Number of steps, up to and including the first success step."""
        return len(self.obs)


def task_file(data_dir: Path, task: str) -> Path:
    """The HDF5 file that holds the demonstrations of ``task`` in ``data_dir``."""
    return Path(data_dir) / f"{task}{TASK_SUFFIX}"


def write_task_file(path: Path, task: str, demos: Sequence[Demo], attrs: dict) -> None:
    """Write ``demos`` of ``task`` to ``path`` atomically (temporary name, fsync, rename)."""
    with atomic_path(path) as tmp, h5py.File(tmp, "w") as f:
        f.attrs["schema_version"] = SCHEMA_VERSION
        f.attrs["task"] = task
        f.attrs["category"] = CATEGORY_OF.get(task, "unknown")
        f.attrs["package_versions"] = json.dumps(package_versions())
        for key, value in attrs.items():
            f.attrs[key] = json.dumps(value) if isinstance(value, dict | list) else value
        for i, demo in enumerate(sorted(demos, key=lambda d: d.seed)):
            g = f.create_group(f"demo_{i:05d}")
            g.create_dataset("obs", data=np.asarray(demo.obs, np.float32))
            g.create_dataset("actions", data=np.asarray(demo.actions, np.float32))
            g.create_dataset("rewards", data=np.asarray(demo.rewards, np.float32))
            g.attrs.update(seed=int(demo.seed), success=True, length=demo.length)


def read_task_file(path: Path) -> tuple[list[Demo], dict]:
    """Read all demonstrations and the file attributes of a task file, or a one-line error."""
    return _read(path, lambda f, task: [_read_demo(f[name], task) for name in sorted(f.keys())])


def read_task_lengths(path: Path) -> tuple[list[int], dict]:
    """The length of each demonstration and the file attributes, from attributes alone (no
    array is read: cheap for indexes and summaries of large files)."""
    return _read(path, lambda f, _: [_demo_length(f[name]) for name in sorted(f.keys())])


def _read(path: Path, body) -> tuple[list, dict]:
    """Open a task file, check its schema version, and return ``body(file, task)`` and the
    file attributes; any problem is a one-line error naming the file."""
    path = Path(path)
    if not path.is_file():
        raise UserError(f"{path}: no such dataset file")
    try:
        with h5py.File(path, "r") as f:
            attrs = {k: decode_attr(v) for k, v in f.attrs.items()}
            version = attrs.get("schema_version")
            if version != SCHEMA_VERSION:
                raise UserError(f"{path}: schema version {version}, expected {SCHEMA_VERSION}")
            contents = body(f, str(attrs["task"]))
    except UserError:
        raise
    except (OSError, KeyError, ValueError) as err:
        raise UserError(f"{path}: not a readable demoformer HDF5 file ({err})") from None
    return contents, attrs


def _demo_length(group: h5py.Group) -> int:
    """A demonstration's length, checked against its arrays' shapes (metadata, not data)."""
    length = int(group.attrs["length"])
    obs, actions = group["obs"].shape, group["actions"].shape
    if obs != (length, OBS_DIM) or actions != (length, ACTION_DIM):
        raise ValueError(f"bad shapes in {group.name}: obs {obs}, actions {actions}")
    return length


def _read_demo(group: h5py.Group, task: str) -> Demo:
    obs, actions = group["obs"][()], group["actions"][()]
    if obs.ndim != 2 or obs.shape[1] != OBS_DIM or actions.shape != (len(obs), ACTION_DIM):
        raise ValueError(f"bad shapes in {group.name}: obs {obs.shape}, actions {actions.shape}")
    return Demo(obs, actions, group["rewards"][()], int(group.attrs["seed"]), task)


def decode_attr(value):
    """An HDF5 attribute as Python: text decoded, JSON lists and dicts parsed, NumPy scalars
    unwrapped."""
    if isinstance(value, bytes):
        value = value.decode()
    if isinstance(value, str) and value[:1] in ("[", "{"):
        return json.loads(value)
    if isinstance(value, np.generic):
        return value.item()
    return value


class DemoDataset:
    """A dataset folder: one HDF5 file per task, read lazily and only for the tasks asked for."""

    def __init__(self, data_dir: Path | str):
        self.root = Path(data_dir)
        if not self.root.is_dir():
            raise UserError(f"{self.root}: no such dataset folder")
        self._cache: dict[str, list[Demo]] = {}

    def available_tasks(self) -> list[str]:
        """Tasks that have a file in this folder."""
        return sorted(p.stem for p in self.root.glob("*.hdf5"))

    def path(self, task: str) -> Path:
        """The file of ``task``'s demonstrations; a one-line error if there is none."""
        path = task_file(self.root, task)
        if not path.is_file():
            raise UserError(f"{self.root}: no demonstrations of {task} (missing {path.name})")
        return path

    def demos(self, task: str, k: int | None = None) -> list[Demo]:
        """The demonstrations of ``task`` ordered by seed; the first ``k`` if ``k`` is given."""
        if task not in self._cache:
            self._cache[task] = read_task_file(self.path(task))[0]
        demos = self._cache[task]
        if k is not None:
            if k < 1:
                raise UserError(f"the number of demonstrations must be at least 1, got {k}")
            if k > len(demos):
                raise UserError(f"{task}: {k} demonstrations asked for, {len(demos)} available")
            demos = demos[:k]
        return demos

    def by_task(self, tasks: Iterable[str], k: int | None = None) -> dict[str, list[Demo]]:
        """The demonstrations of several tasks, by task name."""
        return {task: self.demos(task, k) for task in tasks}


def read_task_into(path: Path, limit: int | None, obs: np.ndarray, actions: np.ndarray) -> None:
    """Read the first ``limit`` demonstrations of a task file end to end into the rows of
    ``obs`` and ``actions`` (sized by ``read_task_lengths``): no per-demonstration copies."""

    def body(f, _):
        start = 0
        for name in sorted(f.keys())[:limit]:
            length = _demo_length(f[name])
            f[name]["obs"].read_direct(obs, dest_sel=np.s_[start : start + length])
            f[name]["actions"].read_direct(actions, dest_sel=np.s_[start : start + length])
            start += length

    _read(path, body)


def observation_stats(obs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension mean and standard deviation of observations [steps, obs_dim]."""
    obs = np.asarray(obs).astype(np.float64)
    return obs.mean(0).astype(np.float32), obs.std(0).astype(np.float32)


def normalization_stats(demos: Iterable[Demo]) -> tuple[np.ndarray, np.ndarray]:
    """Per-dimension mean and standard deviation of the observations of ``demos``."""
    return observation_stats(np.concatenate([d.obs for d in demos]))
