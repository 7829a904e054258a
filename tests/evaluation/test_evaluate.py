"""Evaluation: Wilson intervals, batched rollouts, workers, videos, Meta-World protocol, errors."""

from __future__ import annotations

import json

import numpy as np
import pytest

from demoformer.config import Config
from demoformer.data.store import Demo, read_task_file, task_file, write_task_file
from demoformer.envs.seeds import eval_seed
from demoformer.errors import UserError
from demoformer.evaluation.evaluate import evaluate, format_table
from demoformer.evaluation.rollout import choose_demo
from demoformer.evaluation.rollout import rollout as rollout_batch
from demoformer.experts.scripted import ExpertPolicy

pytestmark = pytest.mark.sim
TASK = "reach-v3"


def rollout(policy, task, demos, seeds, demo_select="seed", **options):
    """The rollout loop with the options evaluation would pass by default."""
    defaults = dict(max_steps=500, stop_at_success=True, rng_seed=0)
    return rollout_batch(policy, task, demos, seeds, demo_select=demo_select,
                         **(defaults | options))  # fmt: skip


@pytest.fixture(scope="module")
def demos(small_data) -> list[Demo]:
    """Real scripted demonstrations of reach-v3."""
    return read_task_file(task_file(small_data, TASK))[0][:3]


def _tiny_policy():
    from demoformer.policies import PolicyConfig, build_policy

    config = PolicyConfig(d_model=16, n_heads=2, n_encoder_layers=1, n_decoder_layers=1, d_ff=32)
    return build_policy(config)


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, demos):
    """A fine-tuned run folder: a tiny freshly initialised transformer and two demonstrations."""
    from demoformer.policies.checkpoint import save_policy

    path = tmp_path_factory.mktemp("run")
    metadata = {
        "kind": "finetune",
        "task": TASK,
        "num_demos": 2,
        "demo_seeds": [d.seed for d in demos[:2]],
    }
    save_policy(path, _tiny_policy(), metadata)
    write_task_file(path / "demonstrations.hdf5", TASK, demos[:2], {})
    return path


class CountingPolicy:
    """A constant-action policy that records the batch size of every call."""

    def __init__(self, inner=None) -> None:
        self.inner = inner
        self.sizes: list[int] = []
        self.reset_rows = 0

    def reset(self, demonstrations, batch=None) -> None:
        self.reset_rows = len(demonstrations)

    def act(self, observations: np.ndarray) -> np.ndarray:
        self.sizes.append(len(observations))
        if self.inner is not None:
            return self.inner.act(observations)
        return np.full((len(observations), 4), 2.0, dtype=np.float32)

    def select(self, indices) -> None:
        pass


def test_expert_rollout_succeeds_and_records_seeds(demos) -> None:
    seeds = [eval_seed(0, i) for i in range(4)]
    records = rollout(ExpertPolicy(TASK), TASK, demos, seeds)
    assert [r["seed"] for r in records] == seeds
    assert sum(r["success"] for r in records) >= 3
    assert all(r["demo_seed"] in {d.seed for d in demos} for r in records)
    assert all(r["length"] < 500 for r in records if r["success"])
    expected = [demos[choose_demo(s, len(demos))].seed for s in seeds]
    assert [r["demo_seed"] for r in records] == expected


def test_failed_episodes_record_the_phase_they_stopped_in(demos) -> None:
    """A policy that never moves fails at reaching; the expert's episodes are successes."""
    seeds = [eval_seed(0, i) for i in range(2)]
    still = rollout(CountingPolicy(), TASK, demos, seeds, max_steps=5)
    assert {r["phase"] for r in still} <= {"reach", "grasp", "place"}
    assert all(not r["success"] for r in still)
    expert = rollout(ExpertPolicy(TASK), TASK, demos, seeds)
    assert [r["phase"] == "success" for r in expert] == [r["success"] for r in expert]


def test_finished_episodes_leave_the_batch(demos) -> None:
    policy = CountingPolicy(ExpertPolicy(TASK))
    records = rollout(policy, TASK, demos, [eval_seed(0, i) for i in range(3)])
    assert len({r["length"] for r in records}) > 1, "episodes should end at different steps"
    assert policy.sizes[0] == 3 and policy.sizes[-1] == 1
    assert policy.sizes == sorted(policy.sizes, reverse=True)
    assert sum(policy.sizes) == sum(r["length"] for r in records)
    constant = CountingPolicy()
    rollout(constant, TASK, demos, [eval_seed(0, 0), eval_seed(0, 1)], max_steps=7)
    assert constant.sizes == [2] * 7


def test_all_demos_mode_feeds_every_demo(demos) -> None:
    policy = CountingPolicy()
    records = rollout(policy, TASK, demos, [eval_seed(0, 0), eval_seed(0, 1)], "all", max_steps=3)
    assert policy.reset_rows == 2 * len(demos) and policy.sizes == [2 * len(demos)] * 3
    assert [r["demo_seed"] for r in records] == [None, None]


def test_no_leakage_between_demo_and_evaluation_seeds(demos) -> None:
    with pytest.raises(UserError, match="leakage"):
        rollout(CountingPolicy(), TASK, demos, [demos[0].seed], max_steps=2)


def test_workers_give_identical_results(run_dir, tmp_path) -> None:
    kwargs = dict(episodes=5, seed=3, max_steps=15, batch_size=2, device="cpu")
    one = evaluate(run_dir, TASK, workers=1, out=tmp_path, **kwargs)
    two = evaluate(str(run_dir), TASK, workers=2, **kwargs)
    assert one["per_episode"] == two["per_episode"]
    assert [r["seed"] for r in one["per_episode"]] == [eval_seed(3, i) for i in range(5)]
    written = json.loads((tmp_path / "eval.json").read_text())
    for key in (
        "task",
        "episodes",
        "success_rate",
        "success_ci95",
        "mean_return",
        "mean_length",
        "seed",
        "demo_select",
        "max_steps",
        "run",
        "per_episode",
    ):
        assert key in written
    assert set(written["per_episode"][0]) == {
        "episode",
        "seed",
        "demo_seed",
        "success",
        "return",
        "length",
        "phase",
        "max_lift",
        "closest_to_target",
    }
    assert sum(written["phases"].values()) == written["episodes"]
    assert written["phases"]["success"] == round(written["success_rate"] * written["episodes"])
    assert written["per_episode"] == one["per_episode"] and written["run"] == str(run_dir)
    assert "success rate" in format_table(one)


def test_a_spawned_worker_reproduces_this_process(run_dir) -> None:
    import multiprocessing

    from demoformer.evaluation.finetuned import load_run
    from demoformer.evaluation.workers import _init_worker, _worker, run_batches

    policy, _, run_demos = load_run(run_dir, "cpu")
    batches = [[eval_seed(3, 0), eval_seed(3, 1)], [eval_seed(3, 2)]]
    kwargs = dict(task=TASK, demos=run_demos, demo_select="seed", max_steps=15,
                  stop_at_success=True, rng_seed=3)  # fmt: skip
    local, _ = run_batches(policy, batches, **kwargs)
    ctx = multiprocessing.get_context("spawn")
    counter = ctx.Array("q", [1, 0])  # evaluation generation 1, next batch 0
    with ctx.Pool(1, _init_worker, (counter,)) as pool:
        remote = pool.apply(_worker, (str(run_dir), "cpu", batches, 1, kwargs))
    assert [record for _, part, _ in sorted(remote, key=lambda x: x[0]) for record in part] == local
    assert len({r["return"] for r in local}) == 3


def test_video_frames_are_rendered_and_written(demos, tmp_path) -> None:
    import imageio.v2 as imageio

    from demoformer.evaluation.video import render_episodes

    short = Demo(demos[0].obs[:3], demos[0].actions[:3], demos[0].rewards[:3], demos[0].seed, TASK)
    [path] = render_episodes(
        ExpertPolicy(TASK),
        TASK,
        [short],
        [eval_seed(0, 0)],
        tmp_path / "ep_{:03d}.mp4",
        size=64,
        max_steps=4,
        demo_select="seed",
        stop_at_success=True,
        rng_seed=0,
    )
    frames = list(imageio.get_reader(path).iter_data())
    assert len(frames) == 5 and frames[0].shape == (64, 128, 3)
    for frame in (frames[0], frames[-1]):
        assert frame[:, :64].std() > 10 and frame[:, 64:].std() > 10
    result = evaluate(
        ExpertPolicy(TASK), TASK, episodes=1, max_steps=2, video=1, out=tmp_path, demos=[short]
    )
    assert (tmp_path / "videos" / "episode_000.mp4").stat().st_size > 0
    assert result["videos"] == ["videos/episode_000.mp4"]


class StepCountingPolicy:
    """Acts with the number of steps each row has taken since its episode started."""

    def reset(self, demonstrations, batch=None) -> None:
        self.steps = np.zeros(batch or len(demonstrations))

    def act(self, observations: np.ndarray) -> np.ndarray:
        out = np.repeat(self.steps[:, None] / 100, 4, axis=1)
        self.steps += 1
        return out

    def select(self, indices) -> None:
        self.steps = self.steps[list(indices)]


def test_agent_restarts_only_the_masked_environments(demos) -> None:
    from demoformer.evaluation.agent import MetaWorldAgent

    agent = MetaWorldAgent(StepCountingPolicy(), demos)
    obs = np.zeros((3, 39))
    agent.reset(np.ones(3, bool))
    agent.eval_action(obs)
    agent.eval_action(obs)
    agent.reset(np.array([False, True, False]))
    np.testing.assert_allclose(agent.eval_action(obs)[:, 0], [0.02, 0.0, 0.02])
    agent.reset(np.array([True, False, False]))
    np.testing.assert_allclose(agent.eval_action(obs)[:, 0], [0.0, 0.01, 0.03])
    agent.reset(np.array([False, False, True]))
    np.testing.assert_allclose(agent.eval_action(obs)[:, 0], [0.01, 0.02, 0.0])
    assert agent.copies <= 3


def test_agent_with_learned_policy_matches_separate_episodes(run_dir) -> None:
    from demoformer.evaluation.agent import metaworld_agent
    from demoformer.evaluation.finetuned import load_run

    agent = metaworld_agent(run_dir, demo_index=1, device="cpu")
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(6, 2, 39)).astype(np.float32)
    agent.reset(np.ones(2, bool))
    actions = [agent.eval_action(obs[t]) for t in range(3)]
    agent.reset(np.array([True, False]))
    actions += [agent.eval_action(obs[t]) for t in range(3, 6)]
    policy, _, run_demos = load_run(run_dir, "cpu")
    for env, start in ((0, 3), (1, 0)):
        policy.reset([run_demos[1]], 1)
        expected = [policy.act(obs[t, env : env + 1])[0] for t in range(start, 6)]
        got = [actions[t][env] for t in range(start, 6)]
        np.testing.assert_allclose(got, expected, atol=1e-5)


def test_metaworld_evaluation_agrees_with_ours(demos) -> None:
    from metaworld.evaluation import evaluation

    from demoformer.evaluation.agent import metaworld_agent, mt1_envs

    theirs, *_ = evaluation(metaworld_agent(ExpertPolicy(TASK), demos), mt1_envs(TASK, 2), 6)
    ours = evaluate(ExpertPolicy(TASK), TASK, episodes=6, demos=demos)["success_rate"]
    assert theirs >= 0.8 and ours >= 0.8


def test_bad_inputs_are_user_errors(run_dir, tmp_path, demos) -> None:
    with pytest.raises(UserError, match="episodes"):
        evaluate(run_dir, TASK, episodes=0)
    with pytest.raises(UserError, match="workers"):
        evaluate(run_dir, TASK, episodes=1, workers=0)
    with pytest.raises(UserError):
        evaluate(tmp_path, TASK, episodes=1)
    with pytest.raises(UserError, match="fine-tuned on reach-v3"):
        evaluate(run_dir, "push-v3", episodes=1)
    with pytest.raises(UserError, match="fine-tuned run"):
        from demoformer.policies.checkpoint import save_policy

        save_policy(tmp_path / "pre", _tiny_policy(), {"kind": "pretrain"})
        evaluate(tmp_path / "pre", TASK, episodes=1)
    result = evaluate(run_dir, "push-v3", episodes=1, max_steps=2, allow_task_mismatch=True)
    assert result["task"] == "push-v3" and result["per_episode"][0]["length"] == 2


def test_metaworld_evaluation_of_a_finetuned_run_agrees_with_ours(small_data, tmp_path) -> None:
    """Both protocols measure the same fine-tuned policy: success rates within 3 pooled
    standard errors of each other (Meta-World's own 50 goals vs our evaluation seeds)."""
    from metaworld.evaluation import evaluation

    from demoformer.evaluation.agent import metaworld_agent, mt1_envs
    from demoformer.training.finetune import finetune

    run = finetune(Config().override({
        "adapt.task": TASK, "adapt.num_demos": 6, "adapt.data": str(small_data),
        "adapt.init": "random", "adapt.out": str(tmp_path / "ft"), "policy.d_model": 32,
        "policy.max_demo_tokens": 32, "adapt.steps": 300, "adapt.lr": 3e-3,
    }))  # fmt: skip
    n = 12
    theirs, *_ = evaluation(metaworld_agent(run, device="cpu"), mt1_envs(TASK, 3), n)
    ours = evaluate(run, TASK, episodes=n, max_steps=500)["success_rate"]
    pooled = (theirs + ours) / 2
    error = np.sqrt(max(pooled * (1 - pooled), 0.05) * 2 / n)
    assert abs(theirs - ours) <= 3 * error, (theirs, ours)
