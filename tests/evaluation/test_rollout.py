"""The batched rollout loop: expert episodes succeed with recorded seeds and phases, finished
episodes leave the batch, every demonstration (or all of them end to end) can condition the
policy, evaluation seeds never meet demonstration seeds, and videos are rendered and written."""

from __future__ import annotations

import numpy as np
import pytest

from demoformer.data.store import Demo
from demoformer.envs.seeds import eval_seed
from demoformer.errors import UserError
from demoformer.evaluation.evaluate import evaluate
from demoformer.evaluation.rollout import RolloutSpec, choose_demo
from demoformer.evaluation.rollout import rollout as rollout_batch
from demoformer.experts.scripted import ExpertPolicy

pytestmark = pytest.mark.sim
TASK = "reach-v3"
"""The task of the ``demos`` fixture."""


def rollout(policy, task, demos, seeds, demo_select="seed", **options):
    """The rollout loop with the options evaluation would pass by default."""
    return rollout_batch(policy, task, demos, seeds, RolloutSpec(demo_select, **options))


class CountingPolicy:
    """A constant-action policy that records the batch size of every call."""

    def __init__(self, inner=None) -> None:
        self.inner = inner
        self.sizes: list[int] = []
        self.reset_rows = 0
        self.reset_demos = []

    def reset(self, demonstrations, batch=None) -> None:
        self.reset_rows = len(demonstrations)
        self.reset_demos = list(demonstrations)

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


def test_concat_mode_conditions_every_episode_on_all_demos_end_to_end(demos) -> None:
    policy = CountingPolicy()
    seeds = [eval_seed(0, 0), eval_seed(0, 1)]
    records = rollout(policy, TASK, demos, seeds, "concat", max_steps=3)
    assert policy.reset_rows == 2 and policy.sizes == [2] * 3
    whole = np.concatenate([d.obs for d in demos])
    assert all(np.array_equal(d.obs, whole) for d in policy.reset_demos)
    assert [r["demo_seed"] for r in records] == [None, None]


def test_no_leakage_between_demo_and_evaluation_seeds(demos) -> None:
    with pytest.raises(UserError, match="leakage"):
        rollout(CountingPolicy(), TASK, demos, [demos[0].seed], max_steps=2)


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
        spec=RolloutSpec("seed", max_steps=4, stop_at_success=True, rng_seed=0),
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
