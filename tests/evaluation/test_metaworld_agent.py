"""Meta-World's own evaluation protocol: our agent restarts only the environments it is told to,
matches separate episodes of a learned policy, and Meta-World's ``evaluation`` agrees with ours
on an expert and on a fine-tuned run."""

from __future__ import annotations

import numpy as np
import pytest

from demoformer.config import Config
from demoformer.evaluation.evaluate import evaluate
from demoformer.experts.scripted import ExpertPolicy

pytestmark = pytest.mark.sim
TASK = "reach-v3"
"""The task of the ``demos`` and ``run_dir`` fixtures."""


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


def test_metaworld_evaluation_of_a_finetuned_run_agrees_with_ours(small_data, tmp_path) -> None:
    """Both protocols measure the same fine-tuned policy: success rates within 3 pooled
    standard errors of each other (Meta-World's own 50 goals vs our evaluation seeds)."""
    from metaworld.evaluation import evaluation

    from demoformer.evaluation.agent import metaworld_agent, mt1_envs
    from demoformer.training.finetune import finetune

    run = finetune(Config().override({
        "adapt.task": TASK, "adapt.num_demos": 6, "adapt.data": str(small_data),
        "adapt.init": "random", "adapt.out": str(tmp_path / "ft"), "policy.d_model": 32,
        "policy.n_encoder_layers": 1, "policy.n_decoder_layers": 1, "policy.max_demo_tokens": 16,
        "adapt.steps": 200, "adapt.lr": 1e-2, "adapt.batch_size": 4,  # a quarter to a third succeed
    }))  # fmt: skip
    n, horizon = 12, 100  # both protocols end an episode after 100 steps (successes come sooner)
    # two episodes side by side: each MT1 environment samples its 50 goals when built (0.7 s)
    envs = mt1_envs(TASK, 2, max_episode_steps=horizon)
    theirs, *_ = evaluation(metaworld_agent(run, device="cpu"), envs, n)
    ours = evaluate(run, TASK, episodes=n, max_steps=horizon)["success_rate"]
    pooled = (theirs + ours) / 2
    error = np.sqrt(max(pooled * (1 - pooled), 0.05) * 2 / n)
    assert abs(theirs - ours) <= 3 * error, (theirs, ours)
