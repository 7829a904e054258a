"""What every training test shares: one torch thread, as the reproduction trains, so that equal
runs give equal bits; the tiny configurations of pre-training and fine-tuning runs on the small
simulated dataset, as fixtures (``tiny_sizes``, ``tiny_config``, ``finetune_config``); and toy
demonstrations on disk with the still tinier policy that learns them without a simulator
(``toys``, ``toy_data``)."""

import numpy as np
import pytest
import torch

from demoformer.config import Config, PolicyConfig
from demoformer.data.store import Demo, task_file, write_task_file
from demoformer.envs.catalog import PICK_VAL
from demoformer.io.tensors import load_tensors
from demoformer.training import pretrain as pretrain_module


@pytest.fixture(autouse=True)
def _one_thread():
    """One torch thread for the test, restored after it."""
    previous = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(previous)


TINY = {"policy.d_model": 32, "policy.max_demo_tokens": 32}
"""Policy sizes that train in seconds."""


def _key(name: str) -> str:
    """A test's short option name as a dotted key of the configuration tree."""
    return name if "." in name else "policy.arch" if name == "arch" else f"pretrain.{name}"


def tiny_config(small_data, tmp_path=None, **overrides) -> Config:
    """A seconds-long pre-training run on two reach tasks of reach-to-pick-place."""
    out = str(tmp_path / "run") if tmp_path else "unused"
    values = {
        "pretrain.data": str(small_data),
        "pretrain.setting": "reach-to-pick-place",
        "pretrain.out": out,
        "pretrain.tasks": "reach-v3,button-press-v3",
        "pretrain.steps": 40,
        "pretrain.eval_every": 20,
        "pretrain.validation.demos": 2,
        "pretrain.validation.heldout": 2,
        "pretrain.validation.steps": 5,
        "pretrain.batch_size": 8,
        "pretrain.reptile.inner_batch_size": 8,
        "pretrain.reptile.inner_steps": 4,
        **TINY,
    }
    values.update({_key(k): v for k, v in overrides.items()})
    return Config().override(values)


def finetune_config(small_data, out, **adapt) -> Config:
    """A fine-tuning run on ``small_data`` (``arch`` is the policy's, the rest ``adapt.*``)."""
    arch = {"policy.arch": adapt.pop("arch")} if "arch" in adapt else {}
    values = {"adapt.data": str(small_data), "adapt.out": str(out), **TINY, **arch}
    return Config().override(values | {f"adapt.{k}": v for k, v in adapt.items()})


@pytest.fixture
def tiny_sizes() -> dict:
    """The ``TINY`` policy sizes, as dotted overrides."""
    return dict(TINY)


@pytest.fixture(name="tiny_config")
def _tiny_config_fixture():
    """``tiny_config``: a seconds-long pre-training configuration."""
    return tiny_config


@pytest.fixture(name="finetune_config")
def _finetune_config_fixture():
    """``finetune_config``: a fine-tuning configuration on the small dataset."""
    return finetune_config


class Interrupt(Exception):
    """Raised by ``Toys.die_after`` where a kill would stop pre-training."""


class Toys:
    """Toy demonstrations (actions one fixed function of random observations), the policy and
    pre-training sizes that learn them in seconds, and the checks the option tests share."""

    POLICY = PolicyConfig(d_model=16, n_heads=2, d_ff=32, max_demo_tokens=8)
    SIZES = {"policy.d_model": 16, "policy.n_heads": 2, "policy.d_ff": 32,
             "policy.max_demo_tokens": 8}  # fmt: skip
    """``POLICY`` as dotted overrides."""
    TASKS = ("reach-v3", "button-press-v3", *PICK_VAL)
    """Two of reach-to-pick-place's reach train tasks and its three validation tasks."""
    SHORT = {"steps": 4, "eval_every": 4}
    """``pretrain_config``'s options for four steps and one validation at their end: for the
    tests that compare the weights of runs, not their curves or resuming."""
    Interrupt = Interrupt

    @staticmethod
    def demos(seed: int, count: int = 4, task: str = "push-v3", longest: int = 15) -> list[Demo]:
        """Demonstrations of 5 to ``longest`` steps whose actions are one fixed function of the
        observation."""
        rng = np.random.default_rng(seed)
        weights = rng.normal(size=(39, 4)).astype(np.float32) / 6
        demos = []
        for i in range(count):
            obs = rng.normal(size=(int(rng.integers(5, longest + 1)), 39)).astype(np.float32)
            actions = np.tanh(obs @ weights)
            demos.append(Demo(obs, actions, np.zeros(len(obs), np.float32), i, task))
        return demos

    @staticmethod
    def tasks(seed: int = 0, tasks: int = 2, count: int = 5) -> dict[str, list[Demo]]:
        """Toy tasks ``task0``, ``task1``, ...: demonstrations of 5-25 steps (padded batches),
        one function a task."""
        return {f"task{t}": Toys.demos(seed + 100 * t, count, f"task{t}", longest=25)
                for t in range(tasks)}  # fmt: skip

    @staticmethod
    def pretrain_config(data, out, **pretrain) -> Config:
        """A seconds-long pre-training on the toy reach tasks, validated on the two others."""
        values = {"pretrain.data": str(data), "pretrain.out": str(out), "pretrain.steps": 12,
                  "pretrain.setting": "reach-to-pick-place",
                  "pretrain.tasks": ",".join(Toys.TASKS[:2]), "pretrain.eval_every": 6,
                  "pretrain.validation.demos": 2, "pretrain.validation.heldout": 2,
                  "pretrain.validation.steps": 2, "pretrain.batch_size": 4,
                  "pretrain.reptile.inner_batch_size": 4, "pretrain.reptile.inner_steps": 3,
                  **Toys.SIZES}  # fmt: skip
        return Config().override(values | {f"pretrain.{k}": v for k, v in pretrain.items()})

    @staticmethod
    def weights(run) -> dict[str, torch.Tensor]:
        """A run folder's saved weights."""
        return load_tensors(run / "model.safetensors")

    @staticmethod
    def same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
        """Whether two state dicts hold the same tensors, bit for bit."""
        return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)

    @staticmethod
    def die_after(monkeypatch, steps: int) -> None:
        """Make pre-training's optimizer raise ``Interrupt`` after ``steps`` steps, as a kill
        would stop it."""
        original, calls = pretrain_module.optimizer_step, []

        def dying_step(*args, **kwargs):
            calls.append(1)
            if len(calls) > steps:
                raise Interrupt
            return original(*args, **kwargs)

        monkeypatch.setattr(pretrain_module, "optimizer_step", dying_step)


@pytest.fixture
def toys() -> type[Toys]:
    """``Toys``: toy demonstrations, their policy and pre-training sizes, shared checks."""
    return Toys


@pytest.fixture(scope="module")
def toy_data(tmp_path_factory):
    """A dataset folder of four toy demonstrations of each of ``Toys.TASKS``."""
    root = tmp_path_factory.mktemp("toy")
    for i, task in enumerate(Toys.TASKS):
        write_task_file(task_file(root, task), task, Toys.demos(i, task=task), {})
    return root
