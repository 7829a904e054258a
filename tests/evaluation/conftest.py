"""What the evaluation tests share: real scripted demonstrations of ``reach-v3`` and a
fine-tuned run folder of a tiny, freshly initialised transformer on two of them."""

from __future__ import annotations

import pytest

from demoformer.data.store import Demo, read_task_file, task_file, write_task_file

TASK = "reach-v3"


def tiny_policy():
    """A one-layer transformer of width 16, freshly initialised."""
    from demoformer.policies import PolicyConfig, build_policy

    config = PolicyConfig(d_model=16, n_heads=2, n_encoder_layers=1, n_decoder_layers=1, d_ff=32)
    return build_policy(config)


@pytest.fixture(scope="module")
def demos(small_data) -> list[Demo]:
    """Real scripted demonstrations of reach-v3."""
    return read_task_file(task_file(small_data, TASK))[0][:3]


@pytest.fixture(name="tiny_policy")
def _tiny_policy_fixture():
    """``tiny_policy``: builds a one-layer transformer of width 16."""
    return tiny_policy


@pytest.fixture(scope="module")
def run_dir(tmp_path_factory, demos):
    """A fine-tuned run folder: a tiny freshly initialised transformer and two demonstrations."""
    from demoformer.policies.checkpoint import save_policy

    path = tmp_path_factory.mktemp("run")
    metadata = {
        "kind": "finetune",
        "task": TASK,
        "num_demos": 2,
        "demo_seeds": [d.seed for d in demos[:2]],
    }
    save_policy(path, tiny_policy(), metadata)
    write_task_file(path / "demonstrations.hdf5", TASK, demos[:2], {})
    return path
