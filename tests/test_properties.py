"""Property-based tests (hypothesis) of the pieces whose edge cases are easy to miss: padding
and masks, demonstration sub-sampling, pair sampling, the seed ranges, configuration overrides.
Examples are few and small, so the file runs in seconds."""

from __future__ import annotations

import dataclasses

import numpy as np
import torch
from hypothesis import given, settings
from hypothesis import strategies as st

from demoformer.config import Config
from demoformer.config.args import field_kind, get, keys, override
from demoformer.data.pairs import PairSampler, all_pairs, collate_pairs, pad
from demoformer.data.store import Demo
from demoformer.envs import seeds
from demoformer.errors import UserError
from demoformer.policies.base import subsample_demo

FAST = settings(max_examples=40, deadline=None)
lengths = st.lists(st.integers(1, 12), min_size=1, max_size=6)


def _demos(sizes: list[int], task: str = "reach-v3") -> list[Demo]:
    """Demonstrations whose every entry is its own seed plus the step (easy to trace)."""
    out = []
    for seed, t in enumerate(sizes):
        obs = (seed * 100 + np.arange(t, dtype=np.float32))[:, None].repeat(39, 1)
        out.append(Demo(obs, obs[:, :4].copy(), np.zeros(t, np.float32), seed, task))
    return out


@FAST
@given(lengths, st.integers(1, 5))
def test_pad_keeps_every_step_and_masks_exactly_the_padding(sizes, dim):
    arrays = [np.random.default_rng(t).normal(size=(t, dim)).astype(np.float32) for t in sizes]
    out, mask = pad(arrays)
    assert out.shape == (len(sizes), max(sizes), dim) and mask.shape == out.shape[:2]
    assert mask.sum(1).tolist() == sizes
    assert torch.equal(out[mask], torch.from_numpy(np.concatenate(arrays)))
    assert not out[~mask].any()


@FAST
@given(lengths, st.integers(0, 14))
def test_subsample_keeps_first_and_last_steps_in_order(sizes, max_tokens):
    obs, mask = pad([np.arange(t, dtype=np.float32)[:, None] for t in sizes])
    actions = obs.clone()
    sub_obs, sub_actions, sub_mask = subsample_demo(obs, actions, mask, max_tokens)
    for row, t in enumerate(sizes):
        kept = sub_obs[row, sub_mask[row], 0].tolist()
        want = min(t, max_tokens) if max_tokens > 0 else t
        assert len(kept) == want and len(set(kept)) == want  # no step twice
        assert kept == sorted(kept) and kept[0] == 0
        assert kept[-1] == t - 1 or want == 1  # one token: the first step (found by hypothesis)
        assert torch.equal(sub_obs[row][sub_mask[row]], sub_actions[row][sub_mask[row]])
    assert max_tokens <= 0 or sub_mask.shape[1] <= max_tokens


@FAST
@given(lengths, lengths, st.integers(0, 2**31 - 1))
def test_pairs_are_distinct_demonstrations_of_one_task(sizes, other, seed):
    demos = _demos(sizes)
    n = len(demos)
    pairs = all_pairs(demos)
    assert len(pairs) == (n * (n - 1) if n > 1 else 1)
    assert all(m is not d for m, d in pairs) or n == 1
    by_task = {"reach-v3": demos, "push-v3": _demos(other, "push-v3")}
    sampler = PairSampler(by_task, np.random.default_rng(seed))
    first = sampler.packed.first["reach-v3"]
    for _ in range(5):
        m, d = sampler.pair("reach-v3")
        assert first <= m < first + n and first <= d < first + n and (m != d or n == 1)
    flat = [demo for task in by_task for demo in by_task[task]]
    ids = np.array([sampler.pair("push-v3")[0] for _ in range(3)] + [0], np.int64)
    obs, actions, mask = sampler.packed.gather(ids)
    want_obs, want_mask = pad([flat[i].obs for i in ids])
    assert torch.equal(mask, want_mask) and torch.equal(obs, want_obs)  # gathering == padding
    assert torch.equal(actions, pad([flat[i].actions for i in ids])[0])
    batch = collate_pairs([(flat[i], flat[i]) for i in ids])
    assert batch.mask.sum(1).tolist() == [flat[i].length for i in ids]


stage_seed = st.integers(0, 999)
index = st.integers(0, seeds.SEED_STRIDE - 1)


@FAST
@given(stage_seed, index, stage_seed, index)
def test_seed_ranges_are_disjoint_and_one_to_one(s1, i1, s2, i2):
    demo, evaluation = seeds.demo_seed(s1, i1), seeds.eval_seed(s2, i2)
    assert demo < seeds.EVAL_SEED_BASE <= evaluation < seeds.EXPERT_TRAIN_SEED_BASE
    assert not seeds.is_eval_seed(demo) and seeds.is_eval_seed(evaluation)
    assert (seeds.demo_seed(s2, i2) == demo) == ((s1, i1) == (s2, i2))
    assert (seeds.eval_seed(s1, i1) == evaluation) == ((s1, i1) == (s2, i2))
    train = seeds.expert_train_seed(s1) + i1
    assert seeds.EXPERT_TRAIN_SEED_BASE <= train < seeds.EXPERT_SELECT_SEED_BASE
    select, report = seeds.expert_selection_seeds(i1 % 50 + 1), seeds.expert_report_seeds(50)
    assert not set(select) & set(report)
    assert max(report) < seeds.IMPORTED_SEED_BASE <= seeds.imported_seed(i2) < seeds.SEED_LIMIT


@FAST
@given(stage_seed, index, st.integers(1, 10_000))
def test_validation_seeds_are_disjoint_from_every_other_range(s, i, episodes):
    validation = seeds.validation_seeds(episodes)
    assert validation == seeds.validation_seeds(episodes + 1)[:episodes]  # fixed, not drawn
    others = {seeds.demo_seed(s, i), seeds.eval_seed(s, i), seeds.expert_train_seed(s) + i,
              *seeds.expert_selection_seeds(episodes), *seeds.expert_report_seeds(episodes),
              seeds.imported_seed(i)}  # fmt: skip
    assert len(set(validation)) == episodes and not set(validation) & others
    assert max(seeds.expert_selection_seeds(episodes)) < min(validation)
    assert max(validation) < seeds.EXPERT_REPORT_SEED_BASE
    assert not any(seeds.is_eval_seed(v) for v in validation)


INT_KEYS = sorted(k for k, (cls, name) in keys(Config).items() if field_kind(cls, name)[0] is int)


@FAST
@given(st.sampled_from(INT_KEYS), st.integers(-3, 10_000), st.booleans())
def test_an_override_sets_its_field_and_nothing_else(key, value, as_text):
    base = Config()
    try:
        changed = override(base, {key: str(value) if as_text else value})
    except UserError as err:  # a value the section's own checks refuse, in one line
        assert "\n" not in str(err)
        return
    assert get(changed, key) == value
    assert all(get(changed, k) == get(base, k) for k in keys(Config) if k != key)
    assert dataclasses.asdict(override(changed, {key: get(base, key)})) == dataclasses.asdict(base)
