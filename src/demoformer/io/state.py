"""Resumable training state in one atomic safetensors file, for pre-training and PPO experts
alike: groups of named tensors (``model``, ``best``, ``policy``, ...), the optimiser's moments,
the random generators' states and JSON counters. Nothing is pickled."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch

from demoformer.errors import UserError
from demoformer.io.tensors import load_tensors, read_tensor_metadata, save_tensors_atomic

STATE_DIR = "training_state"
STATE_FILE = f"{STATE_DIR}/state.safetensors"
OPTIMIZER = "optim"


def optimizer_to_tensors(optimizer: torch.optim.Optimizer) -> tuple[dict, dict]:
    """Split an optimiser state dict into named tensors and a JSON-able remainder."""
    sd = optimizer.state_dict()
    tensors, scalars = {}, {}
    for pid, slots in sd["state"].items():
        for key, value in slots.items():
            if torch.is_tensor(value):
                tensors[f"{pid}.{key}"] = value
            else:
                scalars[f"{pid}.{key}"] = value
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def optimizer_from_tensors(optimizer: torch.optim.Optimizer, tensors: dict, info: dict) -> None:
    """Load into ``optimizer`` what ``optimizer_to_tensors`` produced."""
    state: dict[int, dict] = {}
    for name, value in (*tensors.items(), *info["scalars"].items()):
        pid, key = name.split(".", 1)
        state.setdefault(int(pid), {})[key] = value
    optimizer.load_state_dict({"state": state, "param_groups": info["param_groups"]})


def rng_state(rng: np.random.Generator) -> dict:
    """The JSON-able state of a NumPy generator and of torch's CPU generator."""
    return {"numpy": rng.bit_generator.state, "torch": torch.get_rng_state().tolist()}


def restore_rng(rng: np.random.Generator, state: dict) -> None:
    """Restore what ``rng_state`` saved."""
    rng.bit_generator.state = state["numpy"]
    torch.set_rng_state(torch.tensor(state["torch"], dtype=torch.uint8))


@dataclass
class TrainingState:
    """A loaded training state: tensors named ``GROUP.NAME`` and the JSON ``info``."""

    tensors: dict[str, torch.Tensor]
    info: dict

    def group(self, name: str) -> dict[str, torch.Tensor]:
        """The tensors of one group, by their names within it."""
        prefix = f"{name}."
        return {k.removeprefix(prefix): v for k, v in self.tensors.items() if k.startswith(prefix)}

    def restore(
        self, optimizer: torch.optim.Optimizer | None = None, rng: np.random.Generator | None = None
    ) -> None:
        """Load the saved moments into ``optimizer`` and the saved states into ``rng`` (and
        torch's CPU generator)."""
        if optimizer is not None:
            optimizer_from_tensors(optimizer, self.group(OPTIMIZER), self.info["optimizer"])
        if rng is not None:
            restore_rng(rng, self.info["rng"])


def save_state(
    run_dir: Path,
    groups: dict[str, dict[str, torch.Tensor]],
    info: dict,
    optimizer: torch.optim.Optimizer | None = None,
    rng: np.random.Generator | None = None,
) -> None:
    """Write the training state of ``run_dir`` atomically: the tensor ``groups``, ``optimizer``'s
    moments, ``rng``'s state (and torch's) and the counters in ``info``."""
    tensors = {f"{g}.{k}": v for g, group in groups.items() for k, v in group.items()}
    info = dict(info)
    if optimizer is not None:
        opt_tensors, info["optimizer"] = optimizer_to_tensors(optimizer)
        tensors |= {f"{OPTIMIZER}.{k}": v for k, v in opt_tensors.items()}
    if rng is not None:
        info["rng"] = rng_state(rng)
    path = Path(run_dir) / STATE_FILE
    path.parent.mkdir(parents=True, exist_ok=True)
    save_tensors_atomic(path, tensors, metadata={"info": json.dumps(info)})


def load_state(run_dir: Path) -> TrainingState | None:
    """The saved training state of ``run_dir``, or None if it has none."""
    path = Path(run_dir) / STATE_FILE
    if not path.exists():
        return None
    tensors = load_tensors(path)
    return TrainingState(tensors, _info(path))


def saved_info(run_dir: Path) -> dict | None:
    """The info of ``run_dir``'s saved training state (its step, whether it finished), read
    without its tensors; None if it has none."""
    path = Path(run_dir) / STATE_FILE
    return _info(path) if path.exists() else None


def _info(path: Path) -> dict:
    """The info in the metadata of the state file ``path``."""
    try:
        return json.loads(read_tensor_metadata(path)["info"])
    except (KeyError, json.JSONDecodeError) as err:
        raise UserError(f"{path}: training state without readable info ({err})") from None
