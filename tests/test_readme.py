"""The README's quick start runs as printed. The fenced blocks that follow the markers
``<!-- quickstart:shell -->`` and ``<!-- quickstart:python -->`` are run in a fresh folder at toy
size: each command line as printed, with only size options appended (argparse takes the last
occurrence of an option), and the Python snippet with its sizes (fine-tuning steps, episode
steps, episodes) made small."""

import re
import shlex
from pathlib import Path

import pytest

from demoformer.cli import main
from demoformer.envs.rendering import setup_rendering
from demoformer.evaluation import video

README = Path(__file__).parents[1] / "README.md"
TOY = {
    "collect": "--tasks push-v3,within-push:validation,push-wall-v3 --num-demos 2 --workers 1",
    "train": "--tasks push-v3 --profile smoke --val-demos 1 --val-heldout 1",
    "finetune": "--num-demos 2 --profile smoke",
    "evaluate": "--episodes 2 --profile smoke --set eval.max_steps=10",
}
"""Options appended to each quick-start command: fewer tasks, demonstrations (two a task, one of
them held out for validation), steps and episodes (ten steps an evaluated episode: each frame of
its video is a software rendering), and the smoke profile's policy sizes; nothing else."""
PYTHON_SIZES = {r"steps=100\b": "steps=2", r"range\(500\)": "range(10)",
                r"episodes=20\b": "episodes=2, max_steps=10"}  # fmt: skip
OUTPUTS = {
    "collect": ["data/push-wall-v3.hdf5", "data/dataset.json"],
    "train": ["runs/reptile/model.safetensors", "runs/reptile/config.json"],
    "finetune": ["runs/push-wall/model.safetensors"],
    "evaluate": ["runs/push-wall-eval/eval.json", "runs/push-wall-eval/videos/episode_000.mp4"],
}


def block(marker: str) -> str:
    """The fenced block right after ``<!-- quickstart:MARKER -->`` in the README."""
    fence = rf"<!-- quickstart:{marker} -->\n```\w*\n(.*?)\n```"
    found = re.search(fence, README.read_text(), re.S)
    assert found, f"README.md has no quickstart:{marker} block"
    return found.group(1)


def test_quick_start_blocks_are_the_four_stages():
    lines = block("shell").splitlines()
    assert [shlex.split(line, comments=True)[:2] for line in lines] == [
        ["demoformer", stage] for stage in TOY
    ]
    assert "FewShotPolicy" in block("python") and len(block("python").splitlines()) <= 20


def plain_rendering(env, *args, **kwargs):
    """``setup_rendering`` without anti-aliasing and shadows: a software-rendered frame costs a
    quarter of the time (the video's 88 frames were most of this test), the same frames' files."""
    env.model.vis.quality.offsamples = 0
    env.model.light_castshadow[:] = 0
    return setup_rendering(env, *args, **kwargs)


@pytest.mark.sim
def test_quick_start_runs_as_printed_at_toy_size(tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(video, "setup_rendering", plain_rendering)
    for line in block("shell").splitlines():
        argv = shlex.split(line, comments=True)[1:]
        assert main(argv + TOY[argv[0]].split()) == 0, line
        assert all((tmp_path / out).exists() for out in OUTPUTS[argv[0]]), line
    snippet = block("python")
    for size, toy in PYTHON_SIZES.items():
        snippet, count = re.subn(size, toy, snippet)
        assert count == 1, size
    exec(compile(snippet, "README.md", "exec"), {})
    assert (tmp_path / "runs/push-wall-py/model.safetensors").exists()
