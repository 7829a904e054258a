"""Minari datasets (Farama's format for offline data) in and out.

``export_minari`` writes one Minari dataset per task file, with the id
``NAMESPACE/TASK/EXPERT_KIND-v0``, under a datasets root: ``MINARI_DATASETS_PATH=ROOT`` then
``minari.load_dataset(id)`` loads it. Its environment spec names
``demoformer.envs.gym_env:SeededMetaWorldEnv`` (the goal-observable task, ``reset(seed=s)`` the
variation of seed ``s``), so ``recover_environment()`` rebuilds the task and each episode's
``seed`` its variation. Minari stores T + 1 observations per episode: the last one is found by
replaying the actions from the seed (Meta-World is deterministic), or, for demonstrations whose
replay does not give back their observations (imported ones), is the last observation repeated;
the metadata ``demoformer`` entry says which, and records the task, expert, its action noise
(DART demonstrations do not replay: their recorded actions are the expert's, not the executed
ones), seeds and versions.
"""

from __future__ import annotations

import json
import os
import shutil
import tempfile
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np

from demoformer.config.interchange import ExportConfig
from demoformer.data.store import Demo, DemoDataset, read_task_file, task_file
from demoformer.envs.catalog import resolve_tasks
from demoformer.envs.factory import make_env, reset_to_seed
from demoformer.envs.gym_env import ACTION_SPACE, OBSERVATION_SPACE, env_spec
from demoformer.envs.seeds import IMPORTED_SEED_BASE
from demoformer.errors import UserError
from demoformer.io.atomic import check_output_dir
from demoformer.io.platform import package_versions

ROOT_VARIABLE = "MINARI_DATASETS_PATH"
NAMESPACE_FILE = "namespace_metadata.json"
REQUIREMENTS = ["metaworld==3.1.1", "mujoco==3.3.0", "demoformer"]


def dataset_id(namespace: str, task: str, expert_kind: str) -> str:
    """The Minari id of ``task``'s dataset: ``NAMESPACE/TASK/EXPERT_KIND-v0``."""
    return f"{namespace}/{task}/{expert_kind}-v0"


@contextmanager
def datasets_root(root: Path) -> Iterator[None]:
    """Point Minari at the datasets root ``root`` meanwhile (``MINARI_DATASETS_PATH``)."""
    before = os.environ.get(ROOT_VARIABLE)
    os.environ[ROOT_VARIABLE] = str(root)
    try:
        yield
    finally:
        if before is None:
            os.environ.pop(ROOT_VARIABLE, None)
        else:
            os.environ[ROOT_VARIABLE] = before


def final_observation(env, demo: Demo) -> tuple[np.ndarray, bool]:
    """The observation after ``demo``'s last action, and whether it was replayed from the seed
    (True when the replay gives back every stored observation; else the last one repeated)."""
    if demo.seed < IMPORTED_SEED_BASE:
        obs = reset_to_seed(env, demo.seed)
        for t, action in enumerate(demo.actions):
            if not np.allclose(obs, demo.obs[t], atol=1e-5):
                break
            obs = np.asarray(env.step(action)[0], dtype=np.float32)
        else:
            return obs, True
    return demo.obs[-1].copy(), False


def _buffers(task: str, demos: list[Demo]) -> tuple[list, list[bool]]:
    from minari.data_collector import EpisodeBuffer

    env, buffers, replayed = make_env(task), [], []
    for i, demo in enumerate(demos):
        last, ok = final_observation(env, demo)
        steps = demo.length
        buffers.append(EpisodeBuffer(
            id=i, seed=int(demo.seed), observations=np.concatenate([demo.obs, last[None]]),
            actions=demo.actions, rewards=demo.rewards.astype(np.float64),
            terminations=np.arange(steps) == steps - 1, truncations=np.zeros(steps, bool),
        ))  # fmt: skip
        replayed.append(ok)
    env.close()
    return buffers, replayed


def _write_dataset(ident: str, task: str, demos: list[Demo], attrs: dict) -> None:
    import minari

    buffers, replayed = _buffers(task, demos)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        dataset = minari.create_dataset_from_buffers(
            ident, buffers, env=env_spec(task), observation_space=OBSERVATION_SPACE,
            action_space=ACTION_SPACE, algorithm_name=str(attrs.get("expert")),
            author="demoformer", description=f"Successful demonstrations of Meta-World {task} "
            "(goal-observable), exported by demoformer.", requirements=REQUIREMENTS,
        )  # fmt: skip
    record = {k: attrs.get(k) for k in ("expert", "expert_kind", "expert_id", "collection_seed",
                                        "seed_rule", "category", "schema_version")}  # fmt: skip
    record["action_noise"] = float(attrs.get("action_noise", 0.0))
    record |= dict(task=task, seeds=[int(d.seed) for d in demos], final_obs_replayed=replayed,
                   dataset_versions=attrs.get("package_versions"),
                   export_versions=package_versions())  # fmt: skip
    dataset.storage.update_metadata({"demoformer": json.dumps(record)})


def export_minari(data_dir: Path | str, out: Path | str, config: ExportConfig) -> list[str]:
    """Write one Minari dataset per task of ``data_dir`` under the datasets root ``out``;
    returns their ids. Nothing is written if any target exists or any file is unreadable."""
    dataset, out = DemoDataset(data_dir), Path(out)
    tasks = resolve_tasks(config.tasks) if config.tasks else dataset.available_tasks()
    if not tasks:
        raise UserError(f"{data_dir}: no task files (*.hdf5) to export")
    files = {task: read_task_file(task_file(dataset.root, task)) for task in tasks}
    ids = {t: dataset_id(config.namespace, t, a.get("expert_kind", "scripted"))
           for t, (_, a) in files.items()}  # fmt: skip
    if taken := [i for i in ids.values() if (out / i).exists()]:
        raise UserError(f"{out}: already holds the Minari dataset {taken[0]}; use another --out")
    created = not out.exists()
    check_output_dir(out)
    try:
        with tempfile.TemporaryDirectory(dir=out, prefix=".export-") as name:
            tmp = Path(name).resolve()
            with datasets_root(tmp):
                for task, (demos, attrs) in files.items():
                    _write_dataset(ids[task], task, demos, attrs)
            for path in sorted(tmp.rglob(NAMESPACE_FILE)):
                target = out / path.relative_to(tmp)
                target.parent.mkdir(parents=True, exist_ok=True)
                if not target.exists():
                    shutil.copy2(path, target)
            for ident in ids.values():
                (out / ident).parent.mkdir(parents=True, exist_ok=True)
                os.replace(tmp / ident, out / ident)
    except BaseException:
        if created and not any(out.iterdir()):
            out.rmdir()
        raise
    return list(ids.values())


def _open(src: Path):
    """The Minari dataset at ``src`` (a dataset folder, or its ``data`` folder)."""
    from minari import MinariDataset

    data = src / "data" if (src / "data").is_dir() else src
    try:
        return MinariDataset(data)
    except (OSError, ValueError, KeyError) as err:
        raise UserError(f"{src}: not a readable Minari dataset ({err})") from None


def read_minari(src: Path) -> tuple[list[dict], dict]:
    """The episodes of a Minari dataset (fields of ``imports.Episode``: its T + 1 observations
    less the last) and what the task file records of it (path, id; the task and origin)."""
    dataset = _open(Path(src))
    metadata = dataset.storage.metadata
    spec = dataset.env_spec
    ours = json.loads(metadata.get("demoformer", "{}"))
    task = ours.get("task") or (spec.kwargs.get("task") if spec and spec.kwargs else None)
    try:
        ids = list(dataset.episode_indices)
        seeds = [m.get("seed") for m in dataset.storage.get_episode_metadata(ids)]
        episodes = [
            dict(
                name=f"episode {e.id}",
                obs=np.asarray(e.observations)[:-1],
                actions=e.actions,
                rewards=e.rewards,
                seed=s,
            )
            for e, s in zip(dataset.iterate_episodes(ids), seeds, strict=True)
        ]
    except (OSError, KeyError, ValueError, TypeError) as err:
        raise UserError(f"{src}: not a readable Minari dataset ({err})") from None
    source = {"path": str(Path(src).resolve()), "format": "minari", "id": dataset.id}
    if ours:
        source["exported_from"] = {
            k: ours.get(k) for k in ("expert", "expert_kind", "expert_id", "action_noise")
        }
    return episodes, source | {"task": task, "origin": dataset.id}
