"""Augmentation of training batches (``pretrain.*``, ``adapt.*``): observation noise of sigma in
normalised units on real steps only; a common translation of each pair's positions that keeps
differences of positions and actions; temporal dropout of the demonstration's steps. Each is
drawn in training steps from a seeded generator, off in eval mode and at zero; seeded runs
repeat and resume to the same weights. Toy demonstrations, no simulator."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from demoformer.config import Config, FinetuneSpec
from demoformer.config.args import as_dict
from demoformer.data.pairs import collate_pairs
from demoformer.policies import build_policy
from demoformer.policies.features import GOAL, HAND, OBJECT, OBJECT2, POSITION_SLOTS
from demoformer.reproduce import run as run_module
from demoformer.reproduce.cells import Cell
from demoformer.reproduce.grid import cell_config
from demoformer.training.adapt import adapt
from demoformer.training.augment import (
    Augmentation,
    add_obs_noise,
    augmented_loss,
    drop_demo_steps,
    noise_generator,
    translate,
)
from demoformer.training.loss import batch_loss
from demoformer.training.pretrain import train

NEW = ("translate", "demo_dropout")
"""The augmentations added after observation noise (absent from older saved trees)."""


def adapted(toys, obs_noise: float = 0.0, seed: int = 0, dropout: float = 0.0,
            **augmentation: float) -> torch.nn.Module:  # fmt: skip
    """A fresh tiny policy (torch seed 0) fine-tuned 6 steps on toy demonstrations."""
    torch.manual_seed(0)
    policy = build_policy(dataclasses.replace(toys.POLICY, dropout=dropout))
    spec = FinetuneSpec(steps=6, lr=3e-3, batch_size=4, grad_clip=1.0, obs_noise=obs_noise,
                        **augmentation)  # fmt: skip
    adapt(policy, toys.demos(0), np.random.default_rng(seed), spec)
    return policy


def test_obs_noise_moves_real_steps_by_sigma_normalised_and_is_off_in_eval_or_at_zero(toys):
    policy = build_policy(toys.POLICY).train()
    policy.set_normalization(np.zeros(39), np.linspace(0.1, 3.0, 39))
    batch = collate_pairs([(m, n) for m in toys.demos(1, 8) for n in toys.demos(2, 3)])
    generator = noise_generator("cpu", 0)
    state = generator.get_state()
    assert add_obs_noise(policy, batch, 0.0, generator) is batch
    assert add_obs_noise(policy.eval(), batch, 0.5, generator) is batch
    assert torch.equal(generator.get_state(), state)  # nothing drawn
    noisy = add_obs_noise(policy.train(), batch, 0.5, generator)
    for obs, clean, mask in ((noisy.obs, batch.obs, batch.mask),
                             (noisy.demo_obs, batch.demo_obs, batch.demo_mask)):  # fmt: skip
        z = (obs - clean) / policy.obs_std
        assert torch.equal(obs[~mask], clean[~mask])  # padding untouched
        assert float(z[mask].std()) == pytest.approx(0.5, rel=0.1)
    assert torch.equal(noisy.actions, batch.actions) and not torch.equal(noisy.obs, batch.obs)


def test_adapt_with_obs_noise_is_seeded_and_differs_from_clean(toys):
    noisy, again, clean = adapted(toys, 0.3), adapted(toys, 0.3), adapted(toys, 0.0)
    assert toys.same(noisy.state_dict(), again.state_dict())
    assert not toys.same(noisy.state_dict(), clean.state_dict())
    assert not toys.same(adapted(toys, 0.3, seed=1).state_dict(), noisy.state_dict())


def test_policy_trained_with_noise_acts_deterministically(toys):
    policy = adapted(toys, 0.3)
    demo = toys.demos(5)[0]
    runs = []
    for _ in range(2):
        policy.reset([demo], batch=1)
        runs.append(np.stack([policy.act(o[None])[0] for o in demo.obs]))
    np.testing.assert_array_equal(runs[0], runs[1])
    batch = collate_pairs([(demo, demo)])
    outputs = [policy(batch.demo_obs, batch.demo_actions, batch.demo_mask, batch.obs, batch.mask)
               for _ in range(2)]  # fmt: skip
    assert not policy.training and torch.equal(outputs[0], outputs[1])


@pytest.mark.parametrize("method", ["multitask", "reptile"])
def test_pretraining_with_obs_noise_is_seeded_and_differs_from_clean(
    toys, method, toy_data, tmp_path
):
    runs = {}
    for name, noise in (("a", 0.2), ("b", 0.2), ("clean", 0.0)):
        config = toys.pretrain_config(toy_data, tmp_path / name, method=method, obs_noise=noise,
                                      **toys.SHORT)  # fmt: skip
        runs[name] = train(config, progress_bar=False)
    assert toys.same(toys.weights(runs["a"]), toys.weights(runs["b"]))
    assert not toys.same(toys.weights(runs["a"]), toys.weights(runs["clean"]))
    saved = [json.loads((runs[n] / "config.json").read_text())["pretrain"] for n in ("a", "clean")]
    assert saved[0]["obs_noise"] == 0.2 and saved[1]["obs_noise"] == 0.0


@pytest.mark.parametrize("augmentation", [{"obs_noise": 0.2},
                                          {"translate": 0.05, "demo_dropout": 0.2}])  # fmt: skip
def test_pretraining_with_augmentation_resumes_to_the_same_weights(
    toys, toy_data, tmp_path, monkeypatch, augmentation
):
    whole = train(toys.pretrain_config(toy_data, tmp_path / "a", method="multitask",
                                       **augmentation), progress_bar=False)  # fmt: skip
    toys.die_after(monkeypatch, 9)  # after the checkpoint at step 6
    config = toys.pretrain_config(toy_data, tmp_path / "b", method="multitask", **augmentation)
    with pytest.raises(toys.Interrupt):
        train(config, progress_bar=False)
    monkeypatch.undo()
    resumed = train(config.override({"pretrain.resume": True}), progress_bar=False)
    assert toys.same(toys.weights(whole), toys.weights(resumed))


def scene_batch(toys, second_object: bool = False):
    """Pairs of toy demonstrations shaped as Meta-World observations: positions in metres and,
    unless ``second_object``, the second object's slots (both frames) all zero."""
    batch = collate_pairs([(m, n) for m in toys.demos(1, 6) for n in toys.demos(2, 3)])
    for obs, mask in ((batch.obs, batch.mask), (batch.demo_obs, batch.demo_mask)):
        obs[~mask] = 0.0
        if not second_object:
            obs[..., OBJECT2] = obs[..., OBJECT2.start + 18 : OBJECT2.stop + 18] = 0.0
    return batch


@pytest.mark.parametrize("second_object", [False, True])
def test_translation_is_one_shift_a_pair_that_keeps_differences_and_actions(toys, second_object):
    policy = build_policy(toys.POLICY).train()
    batch, generator = scene_batch(toys, second_object), noise_generator("cpu", 0)
    state = generator.get_state()
    assert translate(policy, batch, 0.0, generator) is batch
    assert translate(policy.eval(), batch, 0.05, generator) is batch
    assert torch.equal(generator.get_state(), state)  # nothing drawn
    moved = translate(policy.train(), batch, 0.05, generator)
    shifts = []
    for new, old, mask in ((moved.obs, batch.obs, batch.mask),
                           (moved.demo_obs, batch.demo_obs, batch.demo_mask)):  # fmt: skip
        delta = new - old
        assert torch.equal(new[~mask], old[~mask])  # padding untouched
        slots = [s for s in POSITION_SLOTS if second_object or s.start % 18 != OBJECT2.start]
        for s in POSITION_SLOTS:
            if s not in slots:  # an absent object stays absent
                assert torch.equal(new[..., s], old[..., s])
        positions = torch.stack([delta[..., s] for s in slots], dim=2)  # [B, T, slots, 3]
        shift = positions[:, 0, 0]
        assert torch.allclose(positions[mask], shift[:, None, None].expand_as(positions)[mask],
                              atol=1e-6)  # fmt: skip
        others = torch.ones(39, dtype=torch.bool)
        for s in POSITION_SLOTS:
            others[s] = False
        assert torch.equal(new[..., others], old[..., others])
        for a, b in ((HAND, OBJECT), (OBJECT, GOAL), (HAND, GOAL)):
            assert torch.allclose(new[..., a] - new[..., b], old[..., a] - old[..., b], atol=1e-6)
        shifts.append(shift)
    assert torch.allclose(shifts[0], shifts[1], atol=1e-6)  # episode and demonstration alike
    assert float(shifts[0].abs().max()) <= 0.05 and float(shifts[0].std()) > 0.01
    assert torch.equal(moved.actions, batch.actions)
    assert torch.equal(moved.demo_actions, batch.demo_actions)


def test_demo_dropout_masks_steps_of_the_token_budget_keeps_one_and_is_off_in_eval(toys):
    policy = build_policy(dataclasses.replace(toys.POLICY, max_demo_tokens=6)).train()
    batch = collate_pairs([(m, n) for m in toys.demos(1, 8) for n in toys.demos(2, 30, longest=15)])
    generator = noise_generator("cpu", 0)
    state = generator.get_state()
    assert drop_demo_steps(policy, batch, 0.0, generator) is batch
    assert drop_demo_steps(policy.eval(), batch, 0.5, generator) is batch
    assert torch.equal(generator.get_state(), state)
    dropped = drop_demo_steps(policy.train(), batch, 0.5, generator)
    mask = dropped.demo_mask
    assert mask.shape[1] == 6 and bool(mask.any(1).all())
    assert 0.3 < float(mask.sum()) / (6 * len(mask)) < 0.7
    lone = drop_demo_steps(policy, batch, 0.999, generator).demo_mask
    assert torch.equal(lone.sum(1), torch.ones(len(lone), dtype=torch.long))
    assert torch.equal(dropped.obs, batch.obs) and torch.equal(dropped.actions, batch.actions)


def test_demo_dropout_changes_the_training_loss_and_nothing_in_eval_mode(toys):
    policy = build_policy(toys.POLICY)
    batch = collate_pairs([(m, n) for m in toys.demos(1, 4) for n in toys.demos(2, 4)])
    loss = augmented_loss(policy, Augmentation(demo_dropout=0.3), noise_generator("cpu", 0))
    with torch.no_grad():
        policy.eval()
        assert torch.equal(loss(batch), batch_loss(policy, batch))
        policy.train()  # no dropout in toys.POLICY: train and eval differ by the augmentation
        assert not torch.equal(loss(batch), batch_loss(policy, batch))


@pytest.mark.parametrize("augmentation", [{"translate": 0.05}, {"demo_dropout": 0.3}])
def test_adapt_with_augmentation_is_seeded_and_differs_from_clean(toys, augmentation):
    one, again, clean = adapted(toys, **augmentation), adapted(toys, **augmentation), adapted(toys)
    assert toys.same(one.state_dict(), again.state_dict())
    assert not toys.same(one.state_dict(), clean.state_dict())


def test_pretraining_with_translation_and_demo_dropout_is_seeded_and_recorded(
    toys, toy_data, tmp_path
):
    runs = {}
    for name, value in (("a", 0.05), ("b", 0.05), ("clean", 0.0)):
        options = {"translate": value, "demo_dropout": 4 * value, **toys.SHORT}
        config = toys.pretrain_config(toy_data, tmp_path / name, method="multitask", **options)
        runs[name] = train(config, progress_bar=False)
    assert toys.same(toys.weights(runs["a"]), toys.weights(runs["b"]))
    assert not toys.same(toys.weights(runs["a"]), toys.weights(runs["clean"]))
    saved = json.loads((runs["a"] / "config.json").read_text())["pretrain"]
    assert (saved["translate"], saved["demo_dropout"]) == (0.05, 0.2)


def test_augmentation_options_reach_the_cells_and_older_trees_lacking_them_still_match():
    sets = {f"{section}.{name}": 0.05 for section in ("pretrain", "adapt") for name in NEW}
    config = Config().override(sets)
    cell = cell_config(config, "data", "out", Cell("within-push", "reptile", "transformer", 5, 0,
                                                   "push-wall-v3"))  # fmt: skip
    assert all(getattr(cell.adapt, name) == 0.05 for name in NEW)
    with pytest.raises(Exception, match="demo_dropout must be in"):
        Config().override({"adapt.demo_dropout": 1.0})
    old = as_dict(Config())
    for section in ("pretrain", "adapt"):
        for name in NEW:
            del old[section][name]
    assert run_module._what(old) == run_module._what(as_dict(Config()))
    assert run_module._what(old) != run_module._what(as_dict(config))
