"""The resumable demonstration collector: successful episodes only, identical files for any
number of workers or interruptions; noise-injected (DART) collection records clean actions."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from demoformer.config import CollectConfig
from demoformer.data.collect import collect
from demoformer.data.index import dataset_info, format_info, load_index
from demoformer.data.sources import ExpertSource, check_same_origin
from demoformer.data.store import read_task_file, task_file
from demoformer.envs.factory import make_env, reset_to_seed
from demoformer.errors import UserError
from demoformer.experts.scripted import expert_action, scripted_expert

pytestmark = pytest.mark.sim


def test_collect_writes_successful_demos(small_data):
    demos, attrs = read_task_file(task_file(small_data, "reach-v3"))
    assert len(demos) == 6 and attrs["schema_version"] == 1 and attrs["task"] == "reach-v3"
    assert "metaworld" in attrs["package_versions"]
    env = make_env("reach-v3")
    for d in demos:
        assert d.obs.shape == (d.length, 39) and d.actions.shape == (d.length, 4)
        assert np.abs(d.actions).max() <= 1.0
        assert np.array_equal(reset_to_seed(env, d.seed), d.obs[0])
    # the last step of a demonstration is its first success: replay and check
    d = demos[0]
    reset_to_seed(env, d.seed)
    successes = [env.step(a)[4]["success"] for a in d.actions]
    assert successes[-1] == 1.0 and not any(successes[:-1])


def test_top_up_and_worker_count_give_identical_files(tmp_path, small_data):
    a, b = tmp_path / "a", tmp_path / "b"
    collect(["reach-v3"], a, num_demos=3, workers=1, progress_bar=False)
    assert collect(["reach-v3"], a, num_demos=3, workers=1, progress_bar=False) == {"reach-v3": 0}
    assert collect(["reach-v3"], a, num_demos=6, workers=2, progress_bar=False) == {"reach-v3": 3}
    collect(["reach-v3"], b, num_demos=6, workers=2, progress_bar=False)
    for x, y, z in zip(*(read_task_file(task_file(d, "reach-v3"))[0] for d in (a, b, small_data))):
        assert x.seed == y.seed == z.seed
        assert np.array_equal(x.obs, y.obs) and np.array_equal(x.actions, z.actions)


def test_sigkill_midway_then_resume_matches_uninterrupted(tmp_path, small_data, forked_command):
    out = tmp_path / "killed"
    proc = forked_command("collect", "--tasks", "reach,push-v3", "--num-demos", "6", "--out", out,
                          "--workers", "2")  # fmt: skip
    proc.kill_when(lambda: list(out.glob("*.hdf5")))  # with its workers
    for path in out.glob("*.hdf5"):  # whatever is there is complete and readable
        read_task_file(path)
    collect(["reach-v3", "push-v3"], out, num_demos=6, workers=2, progress_bar=False)
    for task in ("reach-v3", "push-v3"):
        got = read_task_file(task_file(out, task))[0]
        want = read_task_file(task_file(small_data, task))[0]
        assert [d.seed for d in got] == [d.seed for d in want]
        assert all(np.array_equal(g.obs, w.obs) for g, w in zip(got, want))


def test_stored_observations_are_the_environments_own_and_replay(tmp_path):
    # door-open's scripted policy shifts the door position inside the array it is handed
    collect(["door-open-v3"], tmp_path, num_demos=1, workers=1, progress_bar=False)
    (demo,), _ = read_task_file(task_file(tmp_path, "door-open-v3"))
    env = make_env("door-open-v3")
    replayed = [reset_to_seed(env, demo.seed)]
    for action in demo.actions[:-1]:
        replayed.append(np.asarray(env.step(action)[0], np.float32))
    assert np.array_equal(np.stack(replayed), demo.obs)


def test_action_noise_executes_noisy_actions_and_records_the_experts_clean_ones(
    tmp_path, small_data
):
    noisy, again = tmp_path / "noisy", tmp_path / "again"
    collect(["reach-v3"], noisy, num_demos=2, workers=1, action_noise=0.5, progress_bar=False)
    demos, attrs = read_task_file(task_file(noisy, "reach-v3"))
    assert len(demos) == 2 and attrs["action_noise"] == 0.5
    assert load_index(noisy)["tasks"]["reach-v3"]["action_noise"] == 0.5
    (row,) = dataset_info(noisy)
    assert row["action_noise"] == 0.5 and " 0.5 " in format_info([row]).splitlines()[1]
    expert = scripted_expert("reach-v3")
    for d in demos:
        assert all(np.array_equal(expert_action(expert, o), a) for o, a in zip(d.obs, d.actions))
    clean = {d.seed: d for d in read_task_file(task_file(small_data, "reach-v3"))[0]}
    for d in demos:
        c = clean[d.seed]
        assert np.array_equal(d.obs[0], c.obs[0])  # the same variation, another trajectory
        assert len(d.obs) != len(c.obs) or not np.array_equal(d.obs, c.obs)
    collect(["reach-v3"], again, num_demos=2, workers=2, action_noise=0.5, progress_bar=False)
    for d, e in zip(demos, read_task_file(task_file(again, "reach-v3"))[0], strict=True):
        assert d.seed == e.seed and np.array_equal(d.obs, e.obs)
        assert np.array_equal(d.actions, e.actions) and np.array_equal(d.rewards, e.rewards)
    for other in (0.1, 0.0):
        with pytest.raises(UserError, match=f"--action-noise 0.5, not {other:g}"):
            collect(["reach-v3"], noisy, num_demos=3, action_noise=other, progress_bar=False)


def test_files_without_action_noise_hold_clean_demonstrations():
    old = dict(expert="metaworld.policies (scripted)", expert_kind="scripted")
    check_same_origin(Path("old.hdf5"), old, ExpertSource().attrs("reach-v3"))
    with pytest.raises(UserError, match="old.hdf5: .*--action-noise 0, not 0.2"):
        check_same_origin(Path("old.hdf5"), old, ExpertSource(action_noise=0.2).attrs("reach-v3"))
    with pytest.raises(UserError, match="action_noise must be at least 0"):
        CollectConfig(action_noise=-0.1)
