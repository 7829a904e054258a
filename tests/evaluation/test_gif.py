"""Small looping GIFs of evaluation episodes beside their demonstrations (for a README)."""

from __future__ import annotations

import imageio.v3 as iio
import numpy as np
import pytest

from demoformer.data.store import Demo
from demoformer.evaluation.evaluate import evaluate
from demoformer.evaluation.video import write_gif


class ZeroPolicy:
    """Stands still: zero actions for every live episode."""

    def reset(self, demonstrations, batch=None) -> None:
        self.batch = batch or len(demonstrations)

    def act(self, observations):
        return np.zeros((len(observations), 4), np.float32)

    def select(self, indices) -> None:
        self.batch = len(indices)


def test_gif_keeps_every_stride_th_frame_and_the_last(tmp_path):
    frames = [np.full((8, 16, 3), 20 * i, np.uint8) for i in range(7)]
    write_gif(tmp_path / "a.gif", frames, fps=40, stride=3)
    kept = iio.imread(tmp_path / "a.gif", index=None)
    assert kept.shape[:3] == (3, 8, 16)  # frames 0, 3, 6
    write_gif(tmp_path / "b.gif", frames[:6], fps=40, stride=3)
    assert iio.imread(tmp_path / "b.gif", index=None).shape[0] == 3  # 0, 3 and the last, 5


@pytest.mark.sim
def test_evaluate_writes_a_gif_beside_the_demonstration(tmp_path):
    from demoformer.data.collect import collect
    from demoformer.data.store import DemoDataset

    collect(["reach-v3"], tmp_path / "data", num_demos=1, workers=1, progress_bar=False)
    demo = DemoDataset(tmp_path / "data").demos("reach-v3")[0]
    short = Demo(demo.obs[:4], demo.actions[:4], demo.rewards[:4], demo.seed, "reach-v3")
    result = evaluate(ZeroPolicy(), "reach-v3", episodes=1, max_steps=6, video=1,
                      video_format="gif", video_size=32, video_stride=2, out=tmp_path,
                      demos=[short])  # fmt: skip
    assert result["videos"] == ["videos/episode_000.gif"]
    frames = iio.imread(tmp_path / "videos" / "episode_000.gif", index=None)
    assert frames.shape[1:3] == (32, 64) and frames.shape[0] == 4  # 7 frames, stride 2
    assert frames[0][:, 32:].std() > 5  # the demonstration's view is rendered
