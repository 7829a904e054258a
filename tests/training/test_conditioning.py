"""Conditioning on all the other demonstrations at once (``adapt.condition=others``,
``eval.demo_select=concat``): each of K demonstrations imitated while conditioned on the other
K - 1 end to end, the held-out measures alike, the options reaching the grid's cells and older
saved trees lacking them still matching. Toy demonstrations, no simulator."""

from __future__ import annotations

import numpy as np
import torch

from demoformer.config import AdaptConfig, Config, FinetuneSpec
from demoformer.config.args import as_dict
from demoformer.data.pairs import all_pairs, concatenated, conditioning_pairs
from demoformer.policies import build_policy
from demoformer.reproduce import run as run_module
from demoformer.reproduce.cells import Cell
from demoformer.reproduce.grid import cell_config
from demoformer.training.adapt import adapt, heldout_pairs
from demoformer.training.fewshot import FewShotPolicy


def test_each_demonstration_is_conditioned_on_the_others_end_to_end(toys):
    demos = toys.demos(0, 3)
    pairs = conditioning_pairs(demos, "others")
    assert [m for m, _ in pairs] == demos
    for i, (_, n) in enumerate(pairs):
        others = [d for j, d in enumerate(demos) if j != i]
        assert np.array_equal(n.obs, np.concatenate([d.obs for d in others]))
        assert np.array_equal(n.actions, np.concatenate([d.actions for d in others]))
        assert len(n.rewards) == len(n.obs) and n.seed == others[0].seed
    assert conditioning_pairs(demos) == all_pairs(demos)
    assert conditioning_pairs(demos[:1], "others") == [(demos[0], demos[0])]
    assert concatenated(demos[:1]) is demos[0]
    held = heldout_pairs(demos[:2], demos[2:], "others")
    assert len(held) == 1 and np.array_equal(held[0][1].obs, concatenated(demos[:2]).obs)


def adapted(toys, condition: str, seed: int = 0) -> torch.nn.Module:
    """A fresh tiny policy (torch seed 0) fine-tuned 6 steps on 4 toy demonstrations."""
    torch.manual_seed(0)
    policy = build_policy(toys.POLICY)
    spec = FinetuneSpec(steps=6, lr=3e-3, batch_size=4, condition=condition)
    adapt(policy, toys.demos(0), np.random.default_rng(seed), spec)
    return policy


def test_fine_tuning_on_the_others_is_seeded_and_differs_from_one_at_a_time(toys):
    others, again, one = adapted(toys, "others"), adapted(toys, "others"), adapted(toys, "one")
    assert toys.same(others.state_dict(), again.state_dict())
    assert not toys.same(others.state_dict(), one.state_dict())


def test_leave_one_out_on_the_others_records_the_conditioning(toys):
    policy = FewShotPolicy.from_config(toys.POLICY, seed=0)
    config = AdaptConfig(steps=6, lr=3e-3, batch_size=4, condition="others", early_stop="loo",
                         eval_every=3)  # fmt: skip
    policy.adapt(toys.demos(0), task="push-v3", config=config)
    assert policy.metadata["condition"] == "others"
    assert policy.metadata["early_stop"]["steps"] == policy.metadata["steps"] in (0, 3, 6)


def test_conditioning_options_reach_the_cells_and_older_trees_lacking_them_still_match():
    config = Config().override({"adapt.condition": "others", "eval.demo_select": "concat"})
    cell = cell_config(config, "data", "out", Cell("within-push", "reptile", "transformer", 5, 0,
                                                   "push-wall-v3"))  # fmt: skip
    assert (cell.adapt.condition, cell.eval.demo_select) == ("others", "concat")
    old = as_dict(Config())
    del old["adapt"]["condition"]
    assert run_module._what(old) == run_module._what(as_dict(Config()))
    assert run_module._what(old) != run_module._what(as_dict(config))
