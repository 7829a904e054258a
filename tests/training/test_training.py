"""The L_bc loss and its masking, Reptile, early stopping, pre-training (with resume and without
leakage) and fine-tuning on K demonstrations."""

from __future__ import annotations

import dataclasses
import json
import math

import numpy as np
import pytest
import torch

from demoformer.config import Config
from demoformer.data.pairs import PairBatch, all_pairs, collate_pairs
from demoformer.data.store import Demo, DemoDataset, task_file, write_task_file
from demoformer.envs.catalog import PICK_VAL
from demoformer.errors import UserError
from demoformer.io.tensors import load_tensors
from demoformer.policies import build_policy
from demoformer.policies.checkpoint import load_policy
from demoformer.training import adapt as adapt_module
from demoformer.training import pretrain as pretrain_module
from demoformer.training.adapt import pairs_loss
from demoformer.training.early_stopping import EarlyStopping
from demoformer.training.loss import batch_loss, bc_loss
from demoformer.training.pretrain import train
from demoformer.training.reptile import Reptile, reptile_step
from demoformer.training.tasks import load_tasks


@pytest.mark.sim
def test_bc_loss_of_padded_batch_equals_pairs_one_by_one(small_data, tiny_config):
    demos = DemoDataset(small_data).demos("push-v3")
    pairs = all_pairs(demos[:3])
    policy = build_policy(tiny_config(small_data).policy)
    with torch.no_grad():
        together = float(batch_loss(policy, collate_pairs(pairs)))
        sums = [float(batch_loss(policy, collate_pairs([p]))) * len(p[0].obs) for p in pairs]
    assert math.isclose(together, sum(sums) / sum(len(m.obs) for m, _ in pairs), rel_tol=1e-5)
    assert len({len(m.obs) for m, _ in pairs}) > 1  # the batch really was padded


def test_bc_loss_ignores_padding():
    pred, target = torch.zeros(1, 3, 4), torch.ones(1, 3, 4)
    target[0, 2] = 100.0
    assert bc_loss(pred, target, torch.tensor([[True, True, False]])).item() == 4.0


def test_reptile_update_equals_formula():
    theta = [torch.tensor([1.0, 2.0]), torch.tensor([[0.5]])]
    w = [torch.tensor([3.0, -2.0]), torch.tensor([[1.5]])]
    reptile_step(theta, w, 0.25)
    assert torch.allclose(theta[0], torch.tensor([1.5, 1.0]))
    assert torch.allclose(theta[1], torch.tensor([[0.75]]))


class SineTasks:
    """Toy regression family: task = (amplitude, phase); the 'policy' maps x to A sin(x + p)."""

    def __init__(self, rng: np.random.Generator):
        self.rng = rng

    def task(self) -> tuple[float, float]:
        return float(self.rng.uniform(0.2, 0.9)), float(self.rng.uniform(0, math.pi))

    def batch(self, size: int, task: tuple[float, float]) -> PairBatch:
        x = torch.from_numpy(self.rng.uniform(-5, 5, (size, 1, 1)).astype(np.float32))
        y = (task[0] * torch.sin(x + task[1])).expand(size, 1, 4)
        mask = torch.ones(size, 1, dtype=torch.bool)
        return PairBatch(x, y, mask, x.expand(size, 1, 39).contiguous(), y.contiguous(), mask)


class SineNet(torch.nn.Module):
    """An MLP with the policies' forward signature (it ignores the demonstration)."""

    def __init__(self):
        super().__init__()
        self.net = torch.nn.Sequential(
            torch.nn.Linear(1, 40),
            torch.nn.Tanh(),
            torch.nn.Linear(40, 40),
            torch.nn.Tanh(),
            torch.nn.Linear(40, 4),
        )

    def forward(self, demo_obs, demo_actions, demo_mask, obs, mask):
        return self.net(obs[..., :1])


def _post_adaptation_loss(net: SineNet, family: SineTasks, task, steps: int = 5) -> float:
    opt = torch.optim.Adam(net.parameters(), lr=0.01)
    support = family.batch(10, task)
    for _ in range(steps):
        adapt_module.optimizer_step(net, opt, support, grad_clip=0)
    with torch.no_grad():
        return float(batch_loss(net, family.batch(200, task)))


def test_reptile_beats_random_initialisation_on_sine_regression():
    torch.manual_seed(0)
    family = SineTasks(np.random.default_rng(0))
    net = SineNet()
    reptile = Reptile(
        net,
        torch.optim.Adam(net.parameters(), lr=0.01),
        inner_steps=5,
        inner_batch_size=10,
        grad_clip=0,
    )

    class Sampler:
        def batch(self, size, task):
            return family.batch(size, task)

    epochs = 50  # (its held-out loss ratio: 0.39 after 30 epochs, 0.25 after 50, 0.27 after 100)
    for epoch in range(epochs):
        tasks = [family.task() for _ in range(4)]
        reptile.meta_epoch(Sampler(), tasks, meta_lr=1.0 - 0.9 * epoch / epochs, device="cpu")
    meta_weights = {k: v.clone() for k, v in net.state_dict().items()}
    reptile_losses, random_losses = [], []
    for seed in range(3):
        held_out = SineTasks(np.random.default_rng(100 + seed))
        for _ in range(4):
            task = held_out.task()
            net.load_state_dict(meta_weights)
            reptile_losses.append(_post_adaptation_loss(net, held_out, task))
            torch.manual_seed(seed)
            random_losses.append(_post_adaptation_loss(SineNet(), held_out, task))
    # Reptile's initialisation adapts in 5 steps to under 60% of the random init's loss
    assert np.mean(reptile_losses) < 0.6 * np.mean(random_losses), (
        np.mean(reptile_losses),
        np.mean(random_losses),
    )


def test_early_stopping_keeps_the_best_weights_and_stops_on_patience():
    stopper = EarlyStopping(patience=2)
    for step, loss in enumerate([3.0, 1.0, 2.0, 1.5]):
        stopper.update(step, loss, {"w": torch.tensor([float(step)])})
    assert stopper.best_step == 1 and stopper.best_weights["w"].item() == 1.0
    assert stopper.should_stop and [h["best"] for h in stopper.history] == [1, 1, 0, 0]


@pytest.mark.sim
@pytest.mark.parametrize("arch", ["transformer", "lstm"])
def test_training_lowers_the_loss(arch, small_data, tmp_path, tiny_config):
    config = tiny_config(
        small_data,
        tmp_path,
        method="multitask",
        arch=arch,
        steps=100,  # (the loss falls to 1% of the untrained policy's by 100 steps)
        lr=2e-3,
        eval_every=100,
        batch_size=8,
    )
    before_policy = build_policy(config.policy)
    dataset = DemoDataset(small_data)
    pairs = [p for t in ("reach-v3", "button-press-v3") for p in all_pairs(dataset.demos(t))]
    train(config, progress_bar=False)
    after_policy, _ = load_policy(tmp_path / "run")
    torch.manual_seed(0)
    before_policy.set_normalization(after_policy.obs_mean, after_policy.obs_std)
    before, after = pairs_loss(before_policy, pairs), pairs_loss(after_policy, pairs)
    assert after < 0.5 * before, (before, after)


@pytest.mark.sim
def test_pretraining_never_loads_test_tasks(small_data, tmp_path, monkeypatch, tiny_config):
    loaded = []
    original = DemoDataset.path  # every read of a task's file asks for its path

    def spy(self, task):
        loaded.append(task)
        return original(self, task)

    monkeypatch.setattr(DemoDataset, "path", spy)
    train(tiny_config(small_data, tmp_path, method="reptile"), progress_bar=False)
    assert set(loaded) == {"reach-v3", "button-press-v3", *PICK_VAL}
    assert "pick-place-v3" not in loaded  # a test task of the setting, present in the folder


@pytest.mark.sim
def test_validation_curve_and_best_step_are_logged(small_data, tmp_path, tiny_config):
    train(tiny_config(small_data, tmp_path, method="reptile"), progress_bar=False)
    records = [
        json.loads(x) for x in (tmp_path / "run" / "metrics.jsonl").read_text().split("\n") if x
    ]
    vals = [r for r in records if "val_loss" in r]
    assert len(vals) >= 2 and all(set(r["val_per_task"]) == set(PICK_VAL) for r in vals)
    best = min(vals, key=lambda r: r["val_loss"])
    _, meta = load_policy(tmp_path / "run")
    assert meta["best_step"] == best["step"] == records[-1]["best_step"]


@pytest.mark.sim
def test_success_validator_is_deterministic_and_leaves_torch_random_state(small_data, tiny_sizes):
    from demoformer.evaluation.validation import success_validator

    config = Config().override({"pretrain.validation.episodes": 3,
                                "eval.max_steps": 10, **tiny_sizes})  # fmt: skip
    demos = DemoDataset(small_data).demos("door-unlock-v3", 2)
    torch.manual_seed(0)
    policy = build_policy(dataclasses.replace(config.policy, dropout=0.5))
    policy.set_normalization(np.zeros(39), np.ones(39))
    state = torch.get_rng_state()  # training's stream: validation must not draw from it
    success = success_validator(config)
    rates = [success(policy, "door-unlock-v3", demos) for _ in range(2)]
    assert rates[0] == rates[1] and rates[0] in (0.0, 1 / 3, 2 / 3, 1.0)
    assert torch.equal(torch.get_rng_state(), state)


class Interrupt(Exception):
    pass


@pytest.mark.sim
@pytest.mark.parametrize("method", ["multitask", "reptile"])
def test_resume_after_kill_equals_uninterrupted(
    method, small_data, tmp_path, monkeypatch, tiny_config
):
    import demoformer.training.reptile as reptile_module

    whole = train(tiny_config(small_data, tmp_path / "a", method=method), progress_bar=False)
    module = pretrain_module if method == "multitask" else reptile_module
    original, calls = module.optimizer_step, []

    def dying_step(*args, **kwargs):
        calls.append(1)
        if len(calls) > 30:  # killed after the checkpoint at step 20, before the end at 40
            raise Interrupt
        return original(*args, **kwargs)

    monkeypatch.setattr(module, "optimizer_step", dying_step)
    config = tiny_config(small_data, tmp_path / "b", method=method)
    with pytest.raises(Interrupt):
        train(config, progress_bar=False)
    monkeypatch.undo()
    with pytest.raises(UserError, match="--resume"):
        train(config, progress_bar=False)
    config = config.override({"pretrain.resume": True})
    with pytest.raises(UserError, match="other options"):
        train(config.override({"pretrain.lr": config.pretrain.lr * 2}), progress_bar=False)
    resumed = train(config, progress_bar=False)
    a, b = load_tensors(whole / "model.safetensors"), load_tensors(resumed / "model.safetensors")
    assert a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)
    assert (whole / "metrics.jsonl").read_text() == (resumed / "metrics.jsonl").read_text()


def _constant_tasks(folder, tasks, value: float) -> None:
    """Four 5-step demonstrations of each of ``tasks`` whose observations all equal ``value``."""
    folder.mkdir(exist_ok=True)
    for task in tasks:
        demos = [Demo(np.full((5, 39), value, np.float32), np.zeros((5, 4), np.float32),
                      np.zeros(5, np.float32), i, task) for i in range(4)]  # fmt: skip
        write_task_file(task_file(folder, task), task, demos, {})


def test_train_data_supplies_the_train_tasks_and_data_the_validation_tasks(tmp_path, tiny_config):
    data, dart = tmp_path / "data", tmp_path / "dart"
    train, validation = ["reach-v3", "button-press-v3"], list(PICK_VAL)
    _constant_tasks(data, train + validation, 0.0)
    _constant_tasks(dart, train, 1.0)
    config = tiny_config(data, tmp_path, **{"pretrain.train_data": str(dart)}).pretrain
    tasks = load_tasks(config)
    assert tasks.train == train and tasks.validation == validation
    assert bool((tasks.train_data.flat_obs() == 1.0).all())
    demos = [d for t in validation for d in tasks.validation_data.adapt[t]]
    assert len(demos) == 2 * len(validation) and all((d.obs == 0.0).all() for d in demos)
    assert bool((load_tasks(tiny_config(data).pretrain).train_data.flat_obs() == 0.0).all())
    with pytest.raises(UserError, match="missing: no such dataset folder"):
        load_tasks(tiny_config(data, **{"pretrain.train_data": str(tmp_path / "missing")}).pretrain)
