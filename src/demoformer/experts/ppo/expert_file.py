"""A learned PPO expert as one safetensors file (policy weights and observation statistics;
its metadata is the JSON spec that rebuilds the network): loading it cannot run code. Also the
experts folder's index (``experts.json``) and an expert's content identity."""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import numpy as np
import torch
from gymnasium.spaces import Box
from torch import nn

from demoformer.config import ACTIVATIONS
from demoformer.envs.catalog import OBS_DIM
from demoformer.errors import UserError
from demoformer.io.atomic import read_json
from demoformer.io.tensors import load_tensors, read_tensor_metadata, save_tensors_atomic

EXPERT_FORMAT = "demoformer-ppo-expert-v1"
EXPERTS_INDEX = "experts.json"
EXPERT_FILE = "model.safetensors"


class PPOExpert:
    """A learned PPO policy acting deterministically (the mean action) on normalised observations.

    ``policy`` is a Stable-Baselines3 ``ActorCriticPolicy``; ``obs_rms`` its running observation
    statistics (read at each call, so a live training run can be evaluated as it learns).
    """

    def __init__(self, policy, obs_rms, clip_obs: float, epsilon: float, spec: dict[str, Any]):
        self.policy, self.obs_rms = policy, obs_rms
        self.clip_obs, self.epsilon, self.spec = clip_obs, epsilon, spec

    def get_action(self, obs: np.ndarray) -> np.ndarray:
        """The deterministic action for one observation (VecNormalize's normalisation)."""
        scaled = (obs - self.obs_rms.mean) / np.sqrt(self.obs_rms.var + self.epsilon)
        scaled = np.clip(scaled, -self.clip_obs, self.clip_obs).astype(np.float32)
        action, _ = self.policy.predict(scaled, deterministic=True)
        return action

    def save(self, path: Path) -> None:
        """Write the weights, the observation statistics and the spec to one safetensors file."""
        tensors = {f"policy.{k}": v for k, v in self.policy.state_dict().items()}
        tensors["obs_mean"] = torch.as_tensor(self.obs_rms.mean, dtype=torch.float64)
        tensors["obs_var"] = torch.as_tensor(self.obs_rms.var, dtype=torch.float64)
        spec = dict(self.spec, clip_obs=self.clip_obs, epsilon=self.epsilon)
        save_tensors_atomic(path, tensors, {"format": EXPERT_FORMAT, "spec": json.dumps(spec)})

    @classmethod
    def load(cls, path: Path) -> PPOExpert:
        """Rebuild an expert saved by ``save`` (safetensors and JSON only, never pickle)."""
        from stable_baselines3.common.policies import ActorCriticPolicy
        from stable_baselines3.common.running_mean_std import RunningMeanStd

        metadata = read_tensor_metadata(path)
        if metadata.get("format") != EXPERT_FORMAT:
            raise UserError(
                f"{path}: not a demoformer PPO expert (format {metadata.get('format')})"
            )
        spec = json.loads(metadata["spec"])
        tensors = load_tensors(path)
        policy = ActorCriticPolicy(
            Box(-np.inf, np.inf, (spec["obs_dim"],), np.float32),
            Box(-1.0, 1.0, (spec["act_dim"],), np.float32),
            lr_schedule=lambda _: 0.0,
            net_arch=spec["net_arch"],
            activation_fn=activation_class(spec["activation"]),
        )
        weights = {k.removeprefix("policy."): v for k, v in tensors.items() if k[:7] == "policy."}
        try:
            policy.load_state_dict(weights)
        except RuntimeError:
            raise UserError(f"{path}: weights do not fit the spec in its metadata") from None
        policy.set_training_mode(False)
        obs_rms = RunningMeanStd(shape=(spec["obs_dim"],))
        obs_rms.mean = tensors["obs_mean"].numpy()
        obs_rms.var = tensors["obs_var"].numpy()
        return cls(policy, obs_rms, spec["clip_obs"], spec["epsilon"], spec)


def activation_class(name: str):
    """The torch activation module class called ``name`` (``ppo.activation``)."""
    classes = dict(zip(ACTIVATIONS, (nn.Tanh, nn.ReLU, nn.ELU), strict=True))
    if name not in classes:
        raise UserError(f"unknown activation {name!r}; choose from {', '.join(classes)}")
    return classes[name]


def read_experts_index(experts_dir: Path) -> dict[str, dict]:
    """The per-task summaries in ``EXPERTS/experts.json``, or a one-line error."""
    path = Path(experts_dir) / EXPERTS_INDEX
    if not path.is_file():
        raise UserError(
            f"{experts_dir}: no {EXPERTS_INDEX} (train experts with demoformer expert train)"
        )
    return read_json(path).get("tasks", {})


def expert_identity(path: Path) -> str:
    """A content identity of an expert file, ``sha256:`` and 16 hex digits over its tensors and
    spec (not the file's bytes: safetensors may order the metadata differently each save)."""
    digest = hashlib.sha256()
    spec = json.loads(read_tensor_metadata(path).get("spec", "{}"))
    digest.update(json.dumps(spec, sort_keys=True).encode())
    for name, tensor in sorted(load_tensors(path).items()):
        digest.update(name.encode())
        digest.update(tensor.numpy().tobytes())
    return "sha256:" + digest.hexdigest()[:16]


def load_ppo_expert(experts_dir: Path, task: str) -> PPOExpert:
    """The learned expert for ``task`` in ``experts_dir``, refusing one for another task or
    observation size."""
    summaries = read_experts_index(experts_dir)
    if task not in summaries:
        known = ", ".join(sorted(summaries)) or "none"
        raise UserError(f"{experts_dir}: no expert for {task} (it has: {known})")
    path = Path(experts_dir) / summaries[task]["file"]
    expert = PPOExpert.load(path)
    if expert.spec.get("task") != task:
        raise UserError(f"{path}: expert for {expert.spec.get('task')}, not {task}")
    obs_dim = expert.spec.get("obs_dim")
    if obs_dim != OBS_DIM:
        raise UserError(f"{path}: expert reads {obs_dim}-dim observations, {task} has {OBS_DIM}")
    return expert
