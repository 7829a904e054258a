"""Resumable training state in one atomic safetensors file: weights, optimiser moments, RNG
states and counters (as JSON metadata). Nothing is pickled."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import torch

from demoformer.errors import UserError
from demoformer.policies.checkpoint import load_tensors, read_tensor_metadata, save_tensors_atomic

STATE_FILE = "training_state/state.safetensors"


def optimizer_to_tensors(optimizer: torch.optim.Optimizer, prefix: str = "optim."):
    """Split an optimiser state dict into named tensors and a JSON-able remainder."""
    sd = optimizer.state_dict()
    tensors, scalars = {}, {}
    for pid, slots in sd["state"].items():
        for key, value in slots.items():
            if torch.is_tensor(value):
                tensors[f"{prefix}{pid}.{key}"] = value
            else:
                scalars[f"{pid}.{key}"] = value
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def optimizer_from_tensors(optimizer, tensors: dict, info: dict, prefix: str = "optim.") -> None:
    """Load into ``optimizer`` what ``optimizer_to_tensors`` produced."""
    state: dict[int, dict] = {}
    for name, value in tensors.items():
        if name.startswith(prefix):
            pid, key = name[len(prefix) :].split(".", 1)
            state.setdefault(int(pid), {})[key] = value
    for name, value in info["scalars"].items():
        pid, key = name.split(".", 1)
        state.setdefault(int(pid), {})[key] = value
    optimizer.load_state_dict({"state": state, "param_groups": info["param_groups"]})


def save_state(run_dir: Path, tensors: dict[str, torch.Tensor], info: dict) -> None:
    """Write the training state (tensors plus JSON ``info``) atomically."""
    path = Path(run_dir) / STATE_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    save_tensors_atomic(path, tensors, metadata={"info": json.dumps(info)})


def load_state(run_dir: Path) -> tuple[dict[str, torch.Tensor], dict] | None:
    """The saved training state of ``run_dir``, or None if it has none."""
    path = Path(run_dir) / STATE_FILE
    if not path.exists():
        return None
    tensors = load_tensors(path)
    try:
        info = json.loads(read_tensor_metadata(path)["info"])
    except (KeyError, json.JSONDecodeError) as err:
        raise UserError(f"{path}: training state without readable info ({err})") from None
    return tensors, info


def rng_state(rng: np.random.Generator) -> dict:
    """The JSON-able state of a NumPy generator and of torch's CPU generator."""
    return {"numpy": rng.bit_generator.state, "torch": torch.get_rng_state().tolist()}


def restore_rng(rng: np.random.Generator, state: dict) -> None:
    """Restore what ``rng_state`` saved."""
    rng.bit_generator.state = state["numpy"]
    torch.set_rng_state(torch.tensor(state["torch"], dtype=torch.uint8))
