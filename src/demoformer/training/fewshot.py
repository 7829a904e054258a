"""``FewShotPolicy``: the few-shot job from Python. Load a pre-trained (or fine-tuned) run,
adapt it to a few demonstrations, save it as a run folder, and act, conditioned on a
demonstration, one step at a time (cached decoding), batched or not::

    policy = demoformer.FewShotPolicy.from_pretrained("runs/reptile")
    policy.adapt(demos, steps=100)      # demos: Demo objects, or (obs, actions) pairs
    policy.save("runs/my-task")
    policy.reset(demos[0])              # condition on a demonstration
    action = policy.act(obs)            # obs [39] -> [4], or [B, 39] -> [B, 4]

``demoformer finetune`` and the evaluation's run loading go through this object.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch

from demoformer.config import AdaptConfig, PolicyConfig
from demoformer.data.imports import Episode, check_episodes
from demoformer.data.store import Demo, normalization_stats, read_task_file, write_task_file
from demoformer.envs.catalog import resolve_tasks
from demoformer.errors import UserError
from demoformer.io.platform import resolve_device
from demoformer.io.runs import RunLogger, write_config
from demoformer.policies import DemoConditionedPolicy, build_policy
from demoformer.policies.checkpoint import MODEL_FILE, load_policy, save_policy
from demoformer.training.adapt import adapt
from demoformer.training.augment import AUGMENTATIONS
from demoformer.training.loo import choose_steps

DEMOS_FILE = "demonstrations.hdf5"
LOG_EVERY = 10


def as_demos(demos: Sequence[Any] | Any, task: str) -> list[Demo]:
    """``Demo`` objects as they are; (obs, actions) pairs or {"obs", "actions"} mappings checked
    as ``demoformer import`` checks them (seeds from the imported range)."""
    if isinstance(demos, Demo) or (isinstance(demos, tuple) and len(demos) == 2):
        demos = [demos]
    if all(isinstance(d, Demo) for d in demos):
        return list(demos)
    episodes = []
    for i, d in enumerate(demos):
        obs, actions = (d["obs"], d["actions"]) if isinstance(d, Mapping) else d
        episodes.append(Episode(f"demonstration {i}", obs, actions))
    return check_episodes(episodes, task)


class FewShotPolicy:
    """A demonstration-conditioned policy with its task and demonstrations: adapt, save, act.

    It also has the run-time interface of the policies (``reset(demos, batch)``, ``act``,
    ``select``), so evaluation and the Meta-World agent drive it like any policy.
    """

    def __init__(
        self,
        policy: DemoConditionedPolicy,
        metadata: dict | None = None,
        demos: Sequence[Demo] = (),
        task: str | None = None,
    ) -> None:
        self.module = policy
        self.metadata = dict(metadata or {})
        self.demos = list(demos)
        self.task = task
        self.losses: list[float] = []
        self._conditioning: list[Demo] | None = None
        self._started = False
        self._fresh = False

    @classmethod
    def from_pretrained(cls, run_dir: Path | str, device: str = "cpu") -> FewShotPolicy:
        """The policy of a run folder (pre-trained or fine-tuned; a fine-tuned one brings its
        task and demonstrations)."""
        run_dir = Path(run_dir)
        if not run_dir.is_dir():
            raise UserError(f"{run_dir}: no such run folder")
        policy, metadata = load_policy(run_dir, resolve_device(device))
        demos = read_task_file(run_dir / DEMOS_FILE)[0] if (run_dir / DEMOS_FILE).exists() else []
        return cls(policy, metadata | {"run": str(run_dir)}, demos, metadata.get("task"))

    @classmethod
    def from_config(cls, config: PolicyConfig, seed: int | None = None) -> FewShotPolicy:
        """A policy of fresh Xavier-uniform weights (from torch's generator, seeded with
        ``seed`` if given); its observation statistics are taken from the first demonstrations
        it adapts to (the random-init baseline)."""
        if seed is not None:
            torch.manual_seed(seed)
        fresh = cls(build_policy(config), {"init": "random"})
        fresh._fresh = True
        return fresh

    def to(self, device: str | torch.device) -> FewShotPolicy:
        """Move the weights to ``device`` (``auto``: CUDA when available)."""
        self.module.to(resolve_device(str(device)))
        return self

    def adapt(
        self,
        demos: Sequence[Any],
        steps: int | None = None,
        *,
        task: str | None = None,
        config: AdaptConfig | None = None,
        **changes: Any,
    ) -> list[float]:
        """Fine-tune on all pairs of ``demos`` of ``task`` as ``config`` (the ``adapt`` section:
        method, steps, lr, ...; ``steps`` and ``changes`` replace its fields) says, as
        ``demoformer finetune`` does (``early_stop="loo"``: for the step count chosen on held-out
        demonstrations, see ``training.loo``); they become this policy's demonstrations.
        Returns the losses."""
        task = resolve_tasks(task)[0] if task else self.task
        if task is None:
            raise UserError("adapt() needs task= (the Meta-World task the demonstrations show)")
        changes |= {} if steps is None else {"steps": steps}
        try:  # the one check of the section (types, ranges, choices) gives one-line errors
            config = dataclasses.replace(config or AdaptConfig(), **changes)
        except TypeError as err:
            raise UserError(f"adapt(): {err}") from None
        demos = as_demos(demos, task)
        fresh, self._fresh = self._fresh, False
        if fresh:
            self.module.set_normalization(*normalization_stats(demos))
        steps, stopping = choose_steps(self.module, demos, config, renormalize=fresh)
        rng = np.random.default_rng(config.seed)
        self.losses = adapt(self.module, demos, rng, dataclasses.replace(config, steps=steps))
        source = self.metadata.get("run", self.metadata.get("pretrained_run"))
        method = self.metadata.get("method", self.metadata.get("pretrained_method"))
        self.metadata = {
            "kind": "finetune", "task": task, "num_demos": len(demos),
            "demo_seeds": [d.seed for d in demos], "init": self.metadata.get("init", "pretrained"),
            "steps": steps, "pretrained_run": source,
            "pretrained_method": method,
            "final_loss": self.losses[-1] if self.losses else None,
        }  # fmt: skip
        for name in AUGMENTATIONS:
            if getattr(config, name):
                self.metadata[name] = getattr(config, name)
        if config.condition != "one":
            self.metadata["condition"] = config.condition
        if stopping:
            self.metadata["early_stop"] = stopping
        self.demos, self.task = demos, task
        return self.losses

    def save(self, run_dir: Path | str, config: dict | None = None, source_data: str = "") -> Path:
        """Write a fine-tuned run folder that ``demoformer evaluate`` and ``from_pretrained``
        read: weights, ``policy.json``, the demonstrations, ``config.json``, ``metrics.jsonl``."""
        run_dir = Path(run_dir)
        if (run_dir / MODEL_FILE).exists():
            raise UserError(f"{run_dir}: already holds a fine-tuned model; choose another --out")
        if not self.demos or self.task is None:
            raise UserError("save() needs a policy adapted to demonstrations (call adapt first)")
        run_dir.mkdir(parents=True, exist_ok=True)
        logger = RunLogger(run_dir)
        for i in range(0, len(self.losses), LOG_EVERY):
            logger.log({"step": i + 1, "loss": float(np.mean(self.losses[i : i + LOG_EVERY]))})
        logger.close()
        seeds = [d.seed for d in self.demos]
        write_task_file(run_dir / DEMOS_FILE, self.task, self.demos, {"source_data": source_data})
        resolved = (config or {}) | {"policy": self.module.config.to_dict()}
        write_config(run_dir, resolved | {"kind": "finetune", "demo_seeds": seeds})
        save_policy(run_dir, self.module, self.metadata)
        self.metadata["run"] = str(run_dir)
        return run_dir

    def reset(self, demos: Any = None, batch: int | None = None) -> None:
        """Condition new episodes on ``demos``: one demonstration (for any batch) or one per
        episode of the batch; by default the first of this policy's demonstrations."""
        if demos is None:
            if not self.demos:
                raise UserError("reset() needs demonstrations (none adapted to or given)")
            demos = self.demos[:1]
        self._conditioning = as_demos(demos, self.task or "")
        self._started = batch is not None
        if self._started:
            self.module.reset(self._conditioning, batch)

    def act(self, observations: np.ndarray) -> np.ndarray:
        """Actions in [-1, 1] for one observation [39] (-> [4]) or a batch [B, 39] (-> [B, 4]),
        one step of each episode (cached decoding)."""
        if self._conditioning is None:
            raise UserError("call reset(demos) before act()")
        obs = np.asarray(observations, dtype=np.float32)
        single = obs.ndim == 1
        batch = obs[None] if single else obs
        if not self._started:
            self.module.reset(self._conditioning, len(batch))
            self._started = True
        actions = np.clip(self.module.act(batch), -1.0, 1.0)
        return actions[0] if single else actions

    def select(self, indices: Sequence[int]) -> None:
        """Keep only the episodes at ``indices`` of the running batch."""
        self.module.select(indices)
