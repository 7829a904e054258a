"""The task catalog: 50 Meta-World v3 tasks in three skill categories, the transfer settings
(disjoint train, validation and test lists) and task specs on the command line."""

from __future__ import annotations

import difflib
import random
from collections.abc import Callable
from dataclasses import dataclass
from functools import cache

from demoformer.errors import UserError

MAX_EPISODE_STEPS = 500
"""Meta-World's episode length (``max_path_length``)."""
OBS_DIM = 39
"""The goal-observable observation: the goal position is ``obs[36:39]``."""
ACTION_DIM = 4

CATEGORIES: dict[str, tuple[str, ...]] = {
    "reach": (
        "reach", "reach-wall", "button-press", "button-press-wall", "button-press-topdown",
        "button-press-topdown-wall", "coffee-button", "handle-press", "handle-press-side",
        "door-lock", "door-unlock",
    ),
    "push": (
        "push", "push-wall", "push-back", "coffee-push", "coffee-pull", "soccer", "sweep",
        "sweep-into", "plate-slide", "plate-slide-side", "plate-slide-back",
        "plate-slide-back-side", "door-open", "door-close", "drawer-open", "drawer-close",
        "window-open", "window-close", "faucet-open", "faucet-close", "dial-turn", "lever-pull",
        "handle-pull", "handle-pull-side", "hand-insert",
    ),
    "pick-place": (
        "pick-place", "pick-place-wall", "pick-out-of-hole", "bin-picking", "shelf-place",
        "basketball", "box-close", "assembly", "disassemble", "peg-insert-side",
        "peg-unplug-side", "hammer", "stick-pull", "stick-push",
    ),
}  # fmt: skip
CATEGORIES = {cat: tuple(f"{t}-v3" for t in names) for cat, names in CATEGORIES.items()}
TASKS: tuple[str, ...] = tuple(sorted(t for names in CATEGORIES.values() for t in names))
CATEGORY_OF: dict[str, str] = {t: cat for cat, names in CATEGORIES.items() for t in names}
ROLES = ("train", "validation", "test")


@dataclass(frozen=True)
class Setting:
    """A transfer setting: disjoint train, validation and test task lists."""

    name: str
    train: tuple[str, ...]
    validation: tuple[str, ...]
    test: tuple[str, ...]
    note: str = ""

    def role(self, role: str) -> tuple[str, ...]:
        """The task list of one role (``train``, ``validation`` or ``test``)."""
        if role not in ROLES:
            raise UserError(f"unknown role {role!r}; expected one of {', '.join(ROLES)}")
        return getattr(self, role)


def _v3(*names: str) -> tuple[str, ...]:
    return tuple(f"{n}-v3" for n in names)


def _setting_from(name: str, pool: tuple[str, ...], validation, test, note="") -> Setting:
    train = tuple(t for t in pool if t not in validation and t not in test)
    return Setting(name, train, tuple(validation), tuple(test), note)


_PUSH_VAL = _v3("drawer-open", "window-close", "coffee-pull")
_PICK_TEST = _v3("pick-place", "pick-place-wall", "shelf-place", "bin-picking", "basketball")
PICK_VAL = _v3("box-close", "hammer", "stick-push")
"""Validation of the settings that transfer to pick-place: tasks of the target category outside
the test list, each grasping an object, lifting it and carrying it to a goal that varies, and
each solved by its scripted expert (box-close 86%, hammer 100%, stick-push 100% over 50
variations); validation only selects, so these tasks never train."""
_ML_NOTE = (
    "Meta-World's task lists only: observations stay goal-observable and adaptation is from "
    "demonstrations, not Meta-World's meta-RL protocol."
)


def _metaworld_split(benchmark: str, num_validation: int, seed: int) -> Setting:
    """Meta-World's official ML10/ML45 train/test lists, with a seeded validation slice."""
    train, test = metaworld_benchmark_tasks(benchmark)
    validation = tuple(sorted(random.Random(seed).sample(sorted(train), num_validation)))
    return _setting_from(
        benchmark.lower(), tuple(sorted(train)), validation, tuple(sorted(test)), _ML_NOTE
    )


@cache
def metaworld_benchmark_tasks(benchmark: str) -> tuple[tuple[str, ...], tuple[str, ...]]:
    """(train, test) task names that the ``metaworld`` package defines for ML10 or ML45 (its
    environment classes load here, not when the catalog is imported: 0.45 s)."""
    from metaworld import env_dict

    dicts = {"ML10": (env_dict.ML10_V3["train"], env_dict.ML10_V3["test"]),
             "ML45": (env_dict.ML45_V3["train"], env_dict.ML45_V3["test"])}  # fmt: skip
    train, test = dicts[benchmark]
    return tuple(train), tuple(test)


_WITHIN_PUSH_TEST = _v3("push-wall", "sweep-into", "door-close", "faucet-open", "plate-slide-side")
_SETTINGS: dict[str, Callable[[], Setting]] = {
    "within-push": lambda: _setting_from(
        "within-push", CATEGORIES["push"], _PUSH_VAL, _WITHIN_PUSH_TEST
    ),
    "push-to-pick-place": lambda: _setting_from(
        "push-to-pick-place", CATEGORIES["push"], PICK_VAL, _PICK_TEST
    ),
    "reach-to-pick-place": lambda: _setting_from(
        "reach-to-pick-place", CATEGORIES["reach"], PICK_VAL, _PICK_TEST
    ),
    "ml10": lambda: _metaworld_split("ML10", num_validation=1, seed=0),
    "ml45": lambda: _metaworld_split("ML45", num_validation=5, seed=0),
}
"""How each transfer setting is built, by name (the ML ones read Meta-World's lists)."""
SETTING_NAMES = tuple(_SETTINGS)


def settings() -> dict[str, Setting]:
    """All transfer settings by name."""
    return {name: get_setting(name) for name in SETTING_NAMES}


@cache
def get_setting(name: str) -> Setting:
    """The setting called ``name``, or a one-line error suggesting the closest names."""
    if name not in _SETTINGS:
        raise UserError(f"unknown setting {name!r}{suggest(name, SETTING_NAMES)}")
    return _SETTINGS[name]()


def suggest(name: str, choices) -> str:
    close = difflib.get_close_matches(name, list(choices), n=3, cutoff=0.5)
    return f"; did you mean {', '.join(close)}?" if close else ""


def resolve_tasks(spec: str) -> list[str]:
    """Expand a task spec (comma-separated task names, categories, ``SETTING:ROLE`` or ``all``)
    into an ordered list of unique task names."""
    out: list[str] = []
    for part in (p.strip() for p in spec.split(",")):
        if not part:
            continue
        if part == "all":
            names = list(TASKS)
        elif part in CATEGORIES:
            names = list(CATEGORIES[part])
        elif ":" in part:
            setting, role = part.split(":", 1)
            names = list(get_setting(setting).role(role))
        else:
            name = part if part.endswith("-v3") else f"{part}-v3"
            if name not in CATEGORY_OF:
                raise UserError(f"unknown task {part!r}{suggest(name, TASKS)}")
            names = [name]
        out.extend(n for n in names if n not in out)
    if not out:
        raise UserError(f"task spec {spec!r} names no task")
    return out
