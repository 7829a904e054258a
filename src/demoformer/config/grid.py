"""The sections of the reproduction: the grid of cells, and where parallel units run."""

from __future__ import annotations

from dataclasses import dataclass

from demoformer.config.base import ARCHS, ARM_INITS, Backend, Section, _at_least
from demoformer.errors import UserError


@dataclass
class GridConfig(Section):
    """The reproduction's grid: settings x arms x K x seeds x test tasks (lists comma-separated)."""

    settings: str = "within-push,push-to-pick-place,reach-to-pick-place"
    """Transfer settings (also ml10, ml45)."""
    arms: str = (
        "random:transformer,multitask:transformer,multitask-noft:transformer,"
        "reptile:transformer,reptile:lstm,random:mlp"
    )
    """INIT:ARCH pairs; INIT is random, multitask, multitask-noft (no fine-tuning) or reptile;
    ARCH is transformer, lstm or mlp (random:mlp is per-task behaviour cloning from scratch)."""
    ks: str = "1,5,10"
    """Numbers of demonstrations K to fine-tune on."""
    seeds: str = "0,1"
    """Seeds: each gives its own pre-training, fine-tuning and evaluation episodes."""
    test_tasks: int = 2
    """Evaluate the first N test tasks of each setting (0: all)."""
    train_tasks: int = 0
    """Pre-train on the first N train tasks of each setting (0: all)."""
    data: str = ""
    """Dataset folder (default: OUT/data)."""

    def values(self, name: str) -> list[str]:
        """A comma-separated field as a list."""
        return [v.strip() for v in str(getattr(self, name)).split(",") if v.strip()]

    def arm_list(self) -> list[tuple[str, str]]:
        """(init, arch) pairs, validated."""
        arms = []
        for arm in self.values("arms"):
            init, _, arch = arm.partition(":")
            if init not in ARM_INITS or arch not in ARCHS:
                raise UserError(f"bad arm {arm!r}: expected INIT:ARCH with INIT in {ARM_INITS}")
            arms.append((init, arch))
        return arms

    def check(self) -> None:
        self.arm_list()
        try:
            [int(v) for name in ("ks", "seeds") for v in self.values(name)]
        except ValueError:
            raise UserError(f"ks and seeds must be integers: {self.ks!r}, {self.seeds!r}") from None


@dataclass
class ParallelConfig(Section):
    """Where independent units run (reproduction cells, PPO experts of several tasks)."""

    backend: Backend = "local"
    """local: processes on this machine; ray: Ray tasks (pip install 'demoformer[ray]')."""
    workers: int = 0
    """Units at once (0: the CPU count)."""
    address: str = ""
    """Address of an existing Ray cluster (HEAD:6379; empty: a local Ray instance)."""
    retries: int = 3
    """Ray backend: times a unit is run again after its worker process died (killed, out of
    memory, a lost node); a unit that raises an error is not retried."""

    def check(self) -> None:
        _at_least(self, 0, "workers", "retries")
