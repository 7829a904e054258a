"""What every section of the configuration tree shares: the choices of its Literal fields, the
type check run on creation, and small range checks."""

from __future__ import annotations

import dataclasses
from collections.abc import Iterable
from typing import Literal, get_args

from demoformer.config.args import field_kind
from demoformer.errors import UserError

Arch = Literal["transformer", "lstm", "mlp"]
Method = Literal["reptile", "multitask", "single"]
Start = Literal["pretrained", "random"]
DemoSelect = Literal["seed", "all", "nearest"]
ExpertKind = Literal["scripted", "ppo"]
Backend = Literal["local", "ray"]
Activation = Literal["tanh", "relu", "elu"]
Precision = Literal["fp32", "bf16"]
EarlyStop = Literal["none", "loo"]
ValidationCriterion = Literal["loss", "success"]
ARCHS, METHODS, STARTS = get_args(Arch), get_args(Method), get_args(Start)
DEMO_SELECTS, EXPERT_KINDS, BACKENDS = get_args(DemoSelect), get_args(ExpertKind), get_args(Backend)
ACTIVATIONS = get_args(Activation)
ARM_INITS = ("random", "multitask", "multitask-noft", "reptile")
"""Initialisations of the grid's arms: random, pre-trained (multi-task, or multi-task without
fine-tuning) or Reptile."""


class Section:
    """A section of the tree: its fields are type-checked on creation, then ``check`` runs."""

    def __post_init__(self) -> None:
        check_types(self, type(self).__name__)
        self.check()

    def check(self) -> None:
        """Checks across fields (one-line errors)."""


def _at_least(section: object, least: int, *names: str) -> None:
    """One-line error unless each named field of ``section`` is at least ``least``."""
    for name in names:
        if getattr(section, name) < least:
            raise UserError(f"{name.replace('_', '-')} must be at least {least}")


def check_types(section: object, what: str) -> None:
    """One-line error unless every int / float / bool / str field of ``section`` holds one, and
    every Literal field one of its choices."""
    for f in dataclasses.fields(section):
        kind, choices = field_kind(type(section), f.name)
        if dataclasses.is_dataclass(kind):
            continue
        value = getattr(section, f.name)
        ok = isinstance(value, kind) and not (kind in (int, float) and isinstance(value, bool))
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            ok = True
        if not ok or (choices and value not in choices):
            expected = f"one of {', '.join(choices)}" if choices else f"a {kind.__name__}"
            raise UserError(f"{what} {f.name} must be {expected}, got {value!r}")


def without_defaults(values: dict, defaults: object, names: Iterable[str]) -> dict:
    """``values`` (a section as a dict) less the fields ``names`` that hold their value in
    ``defaults``: options added after runs were saved stay out of their ``config.json``."""
    names = set(names)
    return {k: v for k, v in values.items() if k not in names or v != getattr(defaults, k)}
