"""The training speed paths: the packed pair sampler gives the very batches of Python collation,
the default fp32 CPU path stays bit-for-bit deterministic, and the options that change rounding
(length buckets, bf16 autocast, torch.compile) still compute L_bc and train."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from demoformer.config import Config, PretrainConfig
from demoformer.config.args import as_dict
from demoformer.config.compat import normalize
from demoformer.data.pairs import PackedDemos, PairSampler, collate_pairs
from demoformer.data.store import write_task_file
from demoformer.policies import build_policy
from demoformer.training.adapt import make_optimizer, optimizer_step
from demoformer.training.loss import TrainingLoss, batch_loss


def test_packed_sampler_gives_the_batches_of_python_collation(toys):
    tasks = toys.tasks()
    packed = PairSampler(tasks, np.random.default_rng(3))
    rng = np.random.default_rng(3)
    for task in ("task1", None):
        batch = packed.batch(6, task)
        names = [task] * 6 if task else rng.choice(sorted(tasks), size=6)
        pairs = []
        for name in names:
            m, n = rng.choice(len(tasks[str(name)]), size=2, replace=False)
            pairs.append((tasks[str(name)][m], tasks[str(name)][n]))
        expected = collate_pairs(pairs)
        for field, value in vars(expected).items():
            assert torch.equal(getattr(batch, field), value), field


def test_packed_from_task_files_equals_packed_from_memory(tmp_path, toys):
    tasks = toys.tasks(seed=4)
    for name, demos in tasks.items():
        write_task_file(tmp_path / f"{name}.hdf5", name, demos, {})
    files = {name: tmp_path / f"{name}.hdf5" for name in reversed(list(tasks))}
    read = PackedDemos.from_files(files, 3)
    memory = PackedDemos.from_demos({name: tasks[name][:3] for name in files})
    assert torch.equal(read.obs, memory.obs) and torch.equal(read.actions, memory.actions)
    assert read.first == memory.first and read.count == dict.fromkeys(files, 3)
    ids = np.array([0, 4, 5])
    assert all(torch.equal(a, b) for a, b in zip(read.gather(ids), memory.gather(ids), strict=True))


def _train(toys, loss_options: dict, steps: int = 10, seed: int = 0):
    """A tiny multi-task run; returns its policy and losses."""
    torch.manual_seed(seed)
    policy = build_policy(toys.POLICY).train()
    optimizer = make_optimizer(policy, 3e-3)
    sampler = PairSampler(toys.tasks(), np.random.default_rng(seed))
    loss = TrainingLoss(policy, **loss_options)
    losses = [optimizer_step(policy, optimizer, sampler.batch(8), 1.0, loss) for _ in range(steps)]
    return policy, losses


def test_default_fp32_cpu_path_is_deterministic_and_is_batch_loss(toys):
    first, losses = _train(toys, {})
    second, _ = _train(toys, {})
    pairs = zip(first.state_dict().values(), second.state_dict().values(), strict=True)
    assert all(torch.equal(a, b) for a, b in pairs)
    torch.manual_seed(0)
    policy = build_policy(toys.POLICY).train()
    optimizer = make_optimizer(policy, 3e-3)
    sampler = PairSampler(toys.tasks(), np.random.default_rng(0))
    plain = [optimizer_step(policy, optimizer, sampler.batch(8), 1.0) for _ in range(10)]
    assert plain == losses


def test_length_buckets_compute_the_same_loss(toys):
    policy = build_policy(toys.POLICY)
    batch = PairSampler(toys.tasks(), np.random.default_rng(1)).batch(8)
    assert len(set(batch.mask.sum(1).tolist())) > 2  # a padded batch
    with torch.no_grad():
        plain = float(batch_loss(policy, batch))
        for buckets in (2, 3, 8, 12):
            assert float(TrainingLoss(policy, length_buckets=buckets)(batch)) == pytest.approx(
                plain, rel=1e-5
            )


@pytest.mark.parametrize("options", [{"length_buckets": 3}, {"precision": "bf16"}])
def test_speed_options_train(options, toys):
    _, losses = _train(toys, options, steps=30)
    assert np.mean(losses[-5:]) < 0.7 * np.mean(losses[:5])


def test_bf16_trained_policy_acts_like_its_fp32_copy(toys):
    fp32, _ = _train(toys, {}, steps=10)
    bf16, _ = _train(toys, {"precision": "bf16"}, steps=10)
    demo = toys.tasks(seed=9)["task0"][0]
    actions = []
    for policy in (fp32, bf16):
        policy.reset([demo], batch=1)
        actions.append(np.stack([policy.act(o[None])[0] for o in demo.obs]))
    assert np.abs(actions[0] - actions[1]).max() < 0.05


def test_compile_failure_falls_back_to_eager(monkeypatch, toys):
    def broken(*args, **kwargs):
        raise RuntimeError("no compiler here")

    monkeypatch.setattr(torch, "compile", lambda fn, **options: broken)  # fails on first call
    policy = build_policy(toys.POLICY)
    loss = TrainingLoss(policy, compile=True)
    batch = PairSampler(toys.tasks(), np.random.default_rng(1)).batch(4)
    with pytest.warns(UserWarning, match="torch.compile failed"):
        value = loss(batch)
    assert loss.compiled is None
    assert value.item() == batch_loss(policy, batch).item()


def test_configs_saved_before_the_speed_options_read_them_at_their_defaults():
    old = as_dict(PretrainConfig())
    for name in ("precision", "compile", "length_buckets"):  # a run saved before they existed
        del old[name]
    plain = normalize({"pretrain": as_dict(PretrainConfig())}, Config)
    assert normalize({"pretrain": old}, Config) == plain  # so it still resumes
    fast = as_dict(PretrainConfig(precision="bf16", length_buckets=2))
    assert normalize({"pretrain": fast}, Config) != plain
