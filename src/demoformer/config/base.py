"""What every section of the configuration tree shares: the choices of its Literal fields, the
range that each numeric field declares, and the one check that enforces types and ranges."""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Literal, get_args

from demoformer.config.args import field_kind
from demoformer.errors import UserError

Method = Literal["reptile", "multitask", "single"]
Start = Literal["pretrained", "random"]
DemoSelect = Literal["seed", "all", "nearest", "concat"]
ExpertKind = Literal["scripted", "ppo"]
Backend = Literal["local", "ray"]
Activation = Literal["tanh", "relu", "elu"]
Precision = Literal["fp32", "bf16"]
EarlyStop = Literal["none", "loo"]
ValidationCriterion = Literal["loss", "success"]
METHODS, STARTS = get_args(Method), get_args(Start)
DEMO_SELECTS, EXPERT_KINDS, BACKENDS = get_args(DemoSelect), get_args(ExpertKind), get_args(Backend)
ACTIVATIONS = get_args(Activation)

Range = tuple[float | None, float | None, str]
"""(low, high, kind) of a numeric field: None is unbounded; kind is "closed", "open" (both ends
excluded), "open-low" or "open-high"."""


def ranged(default: Any, low: float | None = None, high: float | None = None,
           kind: str = "closed") -> Any:  # fmt: skip
    """A numeric field with ``default`` whose values must lie in the range (low, high, kind)."""
    return dataclasses.field(default=default, metadata={"range": (low, high, kind)})


def describe_range(low: float | None, high: float | None, kind: str) -> str:
    """A range in words: "at least 1", "greater than 0", "in [0, 1)"."""
    open_low, open_high = kind in ("open", "open-low"), kind in ("open", "open-high")
    if low is None and high is None:
        return "a number"
    if high is None:
        return f"{'greater than' if open_low else 'at least'} {low:g}"
    if low is None:
        return f"{'less than' if open_high else 'at most'} {high:g}"
    return f"in {'(' if open_low else '['}{low:g}, {high:g}{')' if open_high else ']'}"


def in_range(value: float, low: float | None, high: float | None, kind: str) -> bool:
    """Whether ``value`` lies in the range (low, high, kind); NaN never does."""
    open_low, open_high = kind in ("open", "open-low"), kind in ("open", "open-high")
    if math.isnan(value):
        return False
    above = low is None or (value > low if open_low else value >= low)
    below = high is None or (value < high if open_high else value <= high)
    return above and below


class Section:
    """A section of the tree: on creation its fields are type- and range-checked, then
    ``check`` runs (checks across fields)."""

    def __post_init__(self) -> None:
        check_fields(self)
        self.check()

    def check(self) -> None:
        """Checks across fields (one-line errors)."""


def check_fields(section: object) -> None:
    """The one check of every field: a one-line error unless each int / float / bool / str
    field holds one, each field with choices one of them, and each numeric field a value in the
    range its metadata declares."""
    for f in dataclasses.fields(section):
        kind, choices = field_kind(type(section), f.name)
        if dataclasses.is_dataclass(kind) or kind in (list, dict):
            continue
        value = getattr(section, f.name)
        ok = isinstance(value, kind) and not (kind in (int, float) and isinstance(value, bool))
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            ok = True
        if not ok or (choices and value not in choices):
            expected = f"one of {', '.join(choices)}" if choices else f"a {kind.__name__}"
            raise UserError(f"{type(section).__name__} {f.name} must be {expected}, got {value!r}")
        bounds = f.metadata.get("range")
        if bounds is not None and not in_range(value, *bounds):
            raise UserError(f"{f.name} must be {describe_range(*bounds)}, got {value!r}")
