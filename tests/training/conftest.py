"""What every training test shares: one torch thread, as the reproduction trains, so that equal
runs give equal bits; and the tiny configurations of pre-training and fine-tuning runs, as
fixtures (``tiny_sizes``, ``tiny_config``, ``finetune_config``)."""

import pytest
import torch

from demoformer.config import Config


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
