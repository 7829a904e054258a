"""Reptile's inner optimiser (``pretrain.reptile.inner_optimizer``): each choice trains, is
seeded, and differs from the others; SGD's inner step is a plain gradient step. Toy data."""

from __future__ import annotations

import pytest
import torch

from demoformer.policies import PolicyConfig, build_policy
from demoformer.training.adapt import make_optimizer
from demoformer.training.pretrain import train


def test_sgd_and_adam_without_momentum_take_their_textbook_first_step():
    torch.manual_seed(0)
    policy = build_policy(PolicyConfig(arch="mlp", mlp_hidden=8, mlp_layers=1))
    before = [p.detach().clone() for p in policy.parameters()]
    for p in policy.parameters():
        p.grad = torch.full_like(p, 0.5)
    make_optimizer(policy, 0.1, "sgd").step()
    assert all(torch.allclose(p, b - 0.05) for p, b in zip(policy.parameters(), before))
    optimizer = make_optimizer(policy, 0.1, "adam-beta1-0")
    assert optimizer.defaults["betas"] == (0.0, 0.999)


@pytest.mark.parametrize("kind", ["adam-beta1-0", "sgd"])
def test_each_inner_optimizer_trains_reproducibly_and_differently(toys, toy_data, tmp_path, kind):
    def run(name: str, inner: str):
        config = toys.pretrain_config(toy_data, tmp_path / name, method="reptile", patience=0,
                                      **toys.SHORT)  # fmt: skip
        config = config.override({"pretrain.reptile.inner_optimizer": inner})
        return toys.weights(train(config, progress_bar=False))

    first, again, adam = run("a", kind), run("b", kind), run("adam", "adam")
    assert toys.same(first, again) and not toys.same(first, adam)
