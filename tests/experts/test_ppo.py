"""Learned PPO experts: training mechanics on tiny budgets, the saved expert, resuming, the
experts folder feeding ``demoformer collect``, and refusals of mismatched experts."""

from __future__ import annotations

import json
import shutil
from dataclasses import asdict, replace

import numpy as np
import pytest

from demoformer.cli import main
from demoformer.config import ParallelConfig, PPOConfig
from demoformer.data.collect import collect
from demoformer.data.index import dataset_info
from demoformer.data.store import read_task_file, task_file
from demoformer.envs.factory import make_env, reset_to_seed
from demoformer.envs.seeds import expert_report_seeds
from demoformer.experts.ppo.expert_file import PPOExpert, load_ppo_expert, read_experts_index
from demoformer.experts.ppo.train import train_expert, train_experts

pytestmark = pytest.mark.sim

TINY = PPOConfig(
    timesteps=3200,
    n_envs=4,
    n_steps=100,
    batch_size=100,
    n_epochs=5,
    learning_rate=3e-3,
    hidden="64,64",
    activation="relu",
    max_episode_steps=100,
    eval_every=800,
    eval_episodes=1,
    report_episodes=5,
    stop_at_success=2.0,
)
"""3,200 steps (8 rollouts of 4 environments; an evaluation on 1 episode every 2 rollouts, never
stopping early; 5 report episodes): at this learning rate, reach's best checkpoint is weak but
already heads for the goal."""
SHORT = replace(TINY, timesteps=600, eval_every=200, n_envs=2, report_episodes=1)
"""Three evaluations' worth of training (one 200-step rollout of 2 environments each), reported
on 1 episode: for the mechanics of resuming and extending a run."""
HOPELESS = replace(SHORT, timesteps=100, eval_every=100, n_envs=1, max_episode_steps=50)
"""A hundred steps in 1 environment: an expert of a hard task that never succeeds."""


@pytest.fixture(scope="session")
def reach_experts(built_once):
    """A reach expert trained for ``TINY``'s 3,200 steps (reach is easy: it already succeeds at
    times); trained once a session (``built_once``: the pytest-xdist workers share it), only
    read."""
    return built_once("reach-experts", lambda out: train_experts(["reach-v3"], out, TINY))[0]


@pytest.fixture(scope="session")
def short_experts(built_once):
    """A reach expert trained for ``SHORT``'s 600 steps."""
    return built_once("short-experts", lambda out: train_experts(["reach-v3"], out, SHORT))[0]


@pytest.fixture(scope="session")
def hopeless_experts(built_once):
    """``HOPELESS`` experts of pick-place and shelf-place, trained in two worker processes:
    the folder and the summaries that ``train_experts`` returned (once a session)."""
    tasks = ["pick-place-v3", "shelf-place-v3"]

    def build(out):
        return train_experts(tasks, out, HOPELESS, ParallelConfig(workers=2))

    return built_once("hopeless-experts", build)


def test_training_writes_checkpoint_summary_and_logs(reach_experts):
    summaries = read_experts_index(reach_experts)
    assert list(summaries) == ["reach-v3"]
    s = summaries["reach-v3"]
    assert s["timesteps"] == TINY.timesteps and s["stopped_by"] == "budget"
    assert s["report_episodes"] == TINY.report_episodes and 0.0 <= s["success_rate"] <= 1.0
    assert s["best_timesteps"] in (800, 1600, 2400, 3200) and s["wall_time_s"] > 0
    records = [json.loads(line) for line in (reach_experts / "reach-v3/metrics.jsonl").open()]
    assert [r["step"] for r in records] == [800, 1600, 2400, 3200]
    best = max(r["eval_success_rate"] for r in records)
    assert s["selection_success"] == best
    assert any((reach_experts / "reach-v3/tensorboard").rglob("events.out.tfevents*"))
    expert = load_ppo_expert(reach_experts, "reach-v3")
    assert expert.spec["task"] == "reach-v3" and expert.spec["net_arch"]["pi"] == [64, 64]
    # the summary's success rate is the saved expert's on the report variations
    env = make_env("reach-v3")
    successes = []
    for seed in expert_report_seeds(TINY.report_episodes):
        obs, ok = reset_to_seed(env, seed), False
        for _ in range(TINY.max_episode_steps):
            obs, _, _, _, info = env.step(np.clip(expert.get_action(obs), -1, 1))
            if info["success"]:
                ok = True
                break
        successes.append(ok)
    assert np.mean(successes) == pytest.approx(s["success_rate"])


def test_saved_expert_acts_like_the_live_model(tmp_path):
    from demoformer.experts.ppo.trainer import live_expert, make_ppo, make_vec_env

    config = replace(TINY, hidden="16")
    venv = make_vec_env("reach-v3", config)
    model = make_ppo(venv, config, tmp_path / "tb")
    model.learn(800)
    live = live_expert(model, venv, "reach-v3", config)
    live.save(tmp_path / "e.safetensors")
    loaded = PPOExpert.load(tmp_path / "e.safetensors")
    obs = np.random.default_rng(0).normal(size=(5, 39)).astype(np.float32)
    expected, _ = model.predict(venv.normalize_obs(obs), deterministic=True)
    got = np.stack([loaded.get_action(o) for o in obs])
    np.testing.assert_allclose(got, expected, atol=1e-5)


def test_same_seed_same_expert_and_resume(tmp_path, short_experts):
    again = tmp_path / "again"
    train_experts(["reach-v3"], again, SHORT)
    ours = read_experts_index(again)["reach-v3"]
    theirs = read_experts_index(short_experts)["reach-v3"]
    assert ours["identity"] == theirs["identity"]
    # finished: a re-run trains nothing; a larger budget resumes from the saved state
    assert train_expert("reach-v3", again, SHORT)["wall_time_s"] == ours["wall_time_s"]
    longer = train_expert("reach-v3", again, replace(SHORT, timesteps=800))
    assert longer["timesteps"] == 800
    steps = [json.loads(line)["step"] for line in (again / "reach-v3/metrics.jsonl").open()]
    assert steps == [200, 400, 600, 800]
    assert main(["expert", "train", "--tasks", "reach-v3", "--out", str(again),
                 "--timesteps", "800", "--hidden", "64"]) == 2  # fmt: skip


def test_killed_training_resumes_from_its_last_evaluation(tmp_path, forked_command):
    out = tmp_path / "experts"
    default = asdict(PPOConfig())
    options = [f"--{k.replace('_', '-')}={v}" for k, v in asdict(SHORT).items() if v != default[k]]
    cmd = ["expert", "train", "--tasks", "reach-v3", "--out", str(out), *options]
    proc = forked_command(*cmd)
    state = out / "reach-v3/training_state/state.safetensors"
    proc.kill_when(state.exists)
    assert state.exists() and not (out / "reach-v3/expert.json").exists()
    assert main(cmd) == 0
    summary = read_experts_index(out)["reach-v3"]
    assert summary["timesteps"] == SHORT.timesteps
    steps = [json.loads(line)["step"] for line in (out / "reach-v3/metrics.jsonl").open()]
    assert steps == [200, 400, 600]


def test_collect_with_learned_expert_stores_only_successes(tmp_path, reach_experts):
    out = tmp_path / "data"
    # two demonstrations: this weak expert succeeds on 2 of its first 9 attempts (of at most 20)
    added = collect(["reach-v3"], out, num_demos=2, workers=1, progress_bar=False, expert="ppo",
                    experts=str(reach_experts), min_expert_success=0.0)  # fmt: skip
    demos, attrs = read_task_file(task_file(out, "reach-v3"))
    assert added == {"reach-v3": len(demos)} and len(demos) > 0
    assert attrs["expert_kind"] == "ppo"
    assert attrs["expert_id"] == read_experts_index(reach_experts)["reach-v3"]["identity"]
    assert attrs["attempts"] == len(demos) + attrs["failures"]
    assert dataset_info(out)[0]["expert"] == "ppo"
    env = make_env("reach-v3")
    for demo in demos:  # replaying each stored episode's actions reaches success at its end
        reset_to_seed(env, demo.seed)
        for action in demo.actions:
            *_, info = env.step(action)
        assert info["success"]
    # a dataset collected with one expert is never topped up with another
    assert main(["collect", "--tasks", "reach-v3", "--num-demos", "4", "--out", str(out)]) == 2


def test_experts_train_in_worker_processes_and_on_ray_alike(
    hopeless_experts, tmp_path, ray_address
):
    _, summaries = hopeless_experts
    assert sorted(summaries) == ["pick-place-v3", "shelf-place-v3"]  # two worker processes
    assert summaries["pick-place-v3"]["success_rate"] == 0.0
    ray = ParallelConfig(backend="ray", workers=1, address=ray_address)
    on_ray = train_experts(["pick-place-v3"], tmp_path / "ray", HOPELESS, ray)
    assert on_ray["pick-place-v3"]["identity"] == summaries["pick-place-v3"]["identity"]


def test_expert_that_never_succeeds_stores_nothing(hopeless_experts, tmp_path, capsys, monkeypatch):
    from demoformer.data import collect as collect_module

    experts, _ = hopeless_experts
    # a failed episode lasts 500 steps: give up after 3 attempts a demonstration, not 10
    monkeypatch.setattr(collect_module, "ATTEMPTS_PER_DEMO", 3)
    out = tmp_path / "data"
    assert collect(["pick-place-v3"], out, num_demos=2, workers=1, progress_bar=False,
                   expert="ppo", experts=str(experts)) == {}  # fmt: skip
    assert "skipping pick-place-v3" in capsys.readouterr().err
    assert not task_file(out, "pick-place-v3").exists()
    # without the threshold, it gives up after ATTEMPTS_PER_DEMO attempts and stores none
    collect(["pick-place-v3"], out, num_demos=1, workers=1, progress_bar=False, expert="ppo",
            experts=str(experts), min_expert_success=0.0)  # fmt: skip
    demos, attrs = read_task_file(task_file(out, "pick-place-v3"))
    assert demos == [] and attrs["failures"] == attrs["attempts"] == 3
    err = capsys.readouterr().err
    assert "only 0 of 1 demonstrations" in err and "the limit is 3 attempts" in err


def test_expert_info_and_refusals(tmp_path, reach_experts, capsys):
    png = tmp_path / "curves.png"
    assert main(["expert", "info", str(reach_experts), "--curves", "--plot", str(png)]) == 0
    out = capsys.readouterr().out
    assert "reach-v3" in out and "by timesteps: 800:" in out and " 1,600:" in out
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    data = str(tmp_path / "data")
    base = ["collect", "--num-demos", "1", "--out", data, "--expert", "ppo"]
    assert main([*base, "--tasks", "push-v3", "--experts", str(reach_experts)]) == 2
    assert "no expert for push-v3" in capsys.readouterr().err
    assert main([*base, "--tasks", "reach-v3"]) == 2
    assert main([*base, "--tasks", "reach-v3", "--experts", str(tmp_path)]) == 2
    # an index entry pointing at another task's expert, and an expert of another obs size
    forged = tmp_path / "forged"
    shutil.copytree(reach_experts, forged)
    index = json.loads((forged / "experts.json").read_text())
    index["tasks"]["push-v3"] = dict(index["tasks"]["reach-v3"], task="push-v3")
    (forged / "experts.json").write_text(json.dumps(index))
    assert main([*base, "--tasks", "push-v3", "--experts", str(forged)]) == 2
    assert "expert for reach-v3, not push-v3" in capsys.readouterr().err
    expert = PPOExpert.load(forged / "reach-v3/model.safetensors")
    expert.spec["obs_dim"] = 18
    expert.save(forged / "reach-v3/model.safetensors")
    assert main([*base, "--tasks", "reach-v3", "--experts", str(forged)]) == 2
    assert "weights do not fit the spec" in capsys.readouterr().err
    narrow = _policy_with_obs_dim(18, expert.spec)
    PPOExpert(narrow, _Stats(18), 10.0, 1e-8, expert.spec).save(
        forged / "reach-v3/model.safetensors"
    )
    assert main([*base, "--tasks", "reach-v3", "--experts", str(forged)]) == 2
    assert "18-dim observations, reach-v3 has 39" in capsys.readouterr().err
    assert main(["expert", "info", str(tmp_path / "missing")]) == 2
    # the reproduction collects with learned experts when told to, and needs one per task
    reproduce = ["reproduce", "--profile", "smoke", "--out", str(tmp_path / "r"), "--set",
                 "collect.expert=ppo", "--set", f"collect.experts={reach_experts}"]  # fmt: skip
    assert main(reproduce) == 2
    assert "no expert for" in capsys.readouterr().err


class _Stats:
    """Observation statistics of a given size (what ``PPOExpert`` reads)."""

    def __init__(self, dim: int):
        self.mean, self.var = np.zeros(dim), np.ones(dim)


def _policy_with_obs_dim(obs_dim: int, spec: dict):
    """An untrained policy network like the spec's, reading ``obs_dim`` observations."""
    from gymnasium.spaces import Box
    from stable_baselines3.common.policies import ActorCriticPolicy

    from demoformer.experts.ppo.expert_file import activation_class

    return ActorCriticPolicy(
        Box(-np.inf, np.inf, (obs_dim,), np.float32),
        Box(-1.0, 1.0, (4,), np.float32),
        lr_schedule=lambda _: 0.0,
        net_arch=spec["net_arch"],
        activation_fn=activation_class(spec["activation"]),
    )
