"""demo_select=nearest: each episode is conditioned on the demonstration that started closest."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from demoformer.evaluation.rollout import nearest_demos


@dataclass
class Demo:
    obs: np.ndarray


def test_each_episode_gets_the_demonstration_whose_start_is_nearest() -> None:
    starts = np.eye(3, 39)
    demos = [Demo(np.stack([start, start + 5.0])) for start in starts]
    episodes = np.stack([starts[2] + 0.1, starts[0], starts[1] - 0.2, starts[2]])
    assert nearest_demos(demos, episodes) == [2, 0, 1, 2]
