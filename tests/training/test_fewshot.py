"""The few-shot job from Python (``FewShotPolicy``) and a user's own npz demonstrations through
the command line: import, fine-tune, evaluate; and the runnable example."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

import demoformer
from demoformer.cli import main
from demoformer.data.store import read_task_file, task_file
from demoformer.envs.factory import make_env, reset_to_seed
from demoformer.errors import UserError

pytestmark = pytest.mark.sim
TASK = "push-v3"
TINY = ["--set", "policy.d_model=16", "--set", "policy.d_ff=32", "--set", "policy.n_heads=2"]


@pytest.fixture(scope="module")
def own_npz(small_data, tmp_path_factory) -> Path:
    """Three of push's demonstrations as a user's own npz file (obs_I, actions_I)."""
    demos, _ = read_task_file(task_file(small_data, TASK))
    path = tmp_path_factory.mktemp("own") / "mine.npz"
    np.savez(path, **{f"obs_{i}": d.obs for i, d in enumerate(demos[:3])},
             **{f"actions_{i}": d.actions for i, d in enumerate(demos[:3])})  # fmt: skip
    return path


@pytest.fixture(scope="module")
def cli_run(own_npz, tmp_path_factory) -> Path:
    """The npz imported, fine-tuned (random init, tiny policy, 5 steps) and evaluated by the CLI."""
    root = tmp_path_factory.mktemp("cli")
    data, run = root / "data", root / "ft"
    assert main(["import", str(own_npz), "--task", TASK, "--out", str(data)]) == 0
    assert main(["finetune", "--init", "random", "--task", TASK, "--num-demos", "3", "--data",
                 str(data), "--out", str(run), "--steps", "5", *TINY]) == 0  # fmt: skip
    assert main(["evaluate", "--run", str(run), "--episodes", "2", "--max-steps", "10"]) == 0
    return run


def test_cli_imports_finetunes_and_evaluates_own_demos(cli_run):
    result = json.loads((cli_run / "eval.json").read_text())
    assert result["episodes"] == 2 and result["task"] == TASK
    assert all(s >= 4_000_000_000 for s in result["demo_seeds"])  # imported seeds recorded


def test_fewshot_policy_adapts_saves_and_acts(cli_run, own_npz, tmp_path):
    policy = demoformer.FewShotPolicy.from_pretrained(cli_run)
    assert policy.task == TASK and len(policy.demos) == 3
    arrays = np.load(own_npz)
    demos = [(arrays[f"obs_{i}"], arrays[f"actions_{i}"]) for i in range(2)]
    before = policy.module.state_dict()["obs_mean"].clone()
    losses = policy.adapt(demos, steps=3)
    assert len(losses) == 3 and np.isfinite(losses).all()
    assert policy.module.state_dict()["obs_mean"].equal(before)  # pre-trained statistics kept
    run = policy.save(tmp_path / "py")
    again = demoformer.FewShotPolicy.from_pretrained(run)
    assert again.metadata["pretrained_run"] == str(cli_run) and again.metadata["num_demos"] == 2
    env = make_env(TASK)
    obs = reset_to_seed(env, 1_000_000_000)
    policy.reset(demos[0])
    again.reset(demos[0])
    single = policy.act(obs)
    assert single.shape == (4,) and np.abs(single).max() <= 1.0
    np.testing.assert_allclose(again.act(obs), single, atol=1e-6)
    policy.reset(demos[1])
    batch = policy.act(np.stack([obs, obs, obs]))
    assert batch.shape == (3, 4)
    np.testing.assert_allclose(batch[0], batch[2], atol=1e-6)
    policy.reset([demos[0], demos[1]], batch=2)
    assert policy.act(np.stack([obs, obs])).shape == (2, 4)
    with pytest.raises(UserError):
        policy.save(run)  # never overwrites a run
    with pytest.raises(UserError, match="demonstration 0"):
        policy.adapt([(demos[0][0], demos[0][1] * 3)], steps=1)
    result = demoformer.evaluate(again, TASK, demos=again.demos, episodes=2, max_steps=10)
    assert result["episodes"] == 2
    agent = demoformer.metaworld_agent(again)
    agent.reset(np.ones(2, bool))
    assert agent.eval_action(np.stack([obs, obs])).shape == (2, 4)


def test_example_runs(tmp_path, run_as_script):
    script = Path(__file__).parents[2] / "examples" / "own_demos.py"
    args = ["--out", str(tmp_path), "--demos", "2", "--steps", "3", "--episodes", "2",
            "--max-steps", "10", "--task", "reach-v3"]  # fmt: skip
    code, out, err = run_as_script(script, *args)
    assert code == 0, err
    assert "success" in out and (tmp_path / "ft-python" / "model.safetensors").exists()
    assert main(["import", str(tmp_path / "my_demos.npz"), "--task", "reach-v3", "--out",
                 str(tmp_path / "data")]) == 0  # fmt: skip
