"""Command-line options from a configuration dataclass (CleanRL style): one ``--kebab-case``
option per field, its help taken from the docstring written under the field."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import textwrap
from typing import Any, TypeVar

T = TypeVar("T")


def field_docs(cls: type) -> dict[str, str]:
    """The docstring under each field of dataclass ``cls``, by field name."""
    docs: dict[str, str] = {}
    for klass in reversed(cls.__mro__):
        if not dataclasses.is_dataclass(klass):
            continue
        body = ast.parse(textwrap.dedent(inspect.getsource(klass))).body[0].body
        for node, after in zip(body, body[1:]):
            if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
                if isinstance(after, ast.Expr) and isinstance(after.value, ast.Constant):
                    docs[node.target.id] = " ".join(str(after.value.value).split())
    return docs


def add_dataclass_args(parser: argparse.ArgumentParser, cls: type, required=()) -> None:
    """Add one option per field of ``cls`` to ``parser``; ``required`` fields have no default."""
    docs = field_docs(cls)
    for f in dataclasses.fields(cls):
        flag = "--" + f.name.replace("_", "-")
        kind = f.type if isinstance(f.type, type) else eval(f.type)  # noqa: S307 (a builtin)
        help_text = docs.get(f.name, "")
        if kind is bool:
            parser.add_argument(flag, action=argparse.BooleanOptionalAction, default=f.default,
                                help=help_text)  # fmt: skip
        elif f.name in required:
            parser.add_argument(flag, type=kind, required=True, help=help_text)
        else:
            parser.add_argument(flag, type=kind, default=f.default, help=help_text)


def from_args(cls: type[T], args: argparse.Namespace, **extra: Any) -> T:
    """Build ``cls`` from the parsed options that ``add_dataclass_args`` added."""
    values = {f.name: getattr(args, f.name) for f in dataclasses.fields(cls)}
    values.update(extra)
    return cls(**values)
