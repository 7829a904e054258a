"""The configuration tree on the command line (CleanRL style, nested): the docstring under each
field, dotted keys (``pretrain.reptile.inner_lr``), type-checked overrides (profiles, ``--set``)
and one ``--kebab-case`` option per field of the sections a command reads."""

from __future__ import annotations

import argparse
import ast
import dataclasses
import inspect
import textwrap
import typing
from functools import cache
from typing import Any, Literal, TypeVar

from demoformer.errors import UserError

T = TypeVar("T")
TRUE, FALSE = ("true", "1", "yes", "on"), ("false", "0", "no", "off")


@cache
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


@cache
def _hint(cls: type, name: str) -> Any:
    """The resolved type hint of field ``name`` of dataclass ``cls``."""
    return typing.get_type_hints(cls)[name]


def field_kind(cls: type, name: str) -> tuple[type, tuple]:
    """(type, choices) of field ``name`` of dataclass ``cls``: a Literal is ``str`` with its
    choices, a field whose metadata names ``choices`` (a function: a registry's names) is
    ``str`` with those; a list is ``list``; a nested section is its dataclass."""
    hint = _hint(cls, name)
    if typing.get_origin(hint) is Literal:
        return str, typing.get_args(hint)
    if typing.get_origin(hint) in (list, dict):
        return typing.get_origin(hint), ()
    choices = _choices(cls, name)
    return hint, tuple(choices()) if choices else ()


@cache
def _choices(cls: type, name: str) -> Any:
    """The function that field ``name`` of dataclass ``cls`` names for its choices (a
    registry's names, read at each call), or None."""
    return next((f.metadata["choices"] for f in dataclasses.fields(cls)
                 if f.name == name and "choices" in f.metadata), None)  # fmt: skip


def item_kind(cls: type, name: str) -> type:
    """The element type of list field ``name`` of dataclass ``cls``."""
    return typing.get_args(_hint(cls, name))[0]


def leaves(cls: type) -> dict[str, type]:
    """The fields of section ``cls``, each with the section class that declares it (a section
    with ``flat_fields``, such as the policy's, lists its registered parts' fields too)."""
    flat = getattr(cls, "flat_fields", None)
    return flat() if flat else {f.name: cls for f in dataclasses.fields(cls)}


def keys(root: type, prefix: str = "") -> dict[str, tuple[type, str]]:
    """Every leaf field under dataclass ``root``: dotted key -> (its section class, field name)."""
    out: dict[str, tuple[type, str]] = {}
    for name, owner in leaves(root).items():
        kind, _ = field_kind(owner, name)
        if dataclasses.is_dataclass(kind):
            out |= keys(kind, f"{prefix}{name}.")
        else:
            out[prefix + name] = (owner, name)
    return out


def as_dict(tree: Any) -> Any:
    """A section (with its sub-sections) as plain JSON-able values; a section with its own
    ``to_dict`` (the policy's, flat) writes itself."""
    if hasattr(tree, "to_dict"):
        return tree.to_dict()
    if dataclasses.is_dataclass(tree):
        return {f.name: as_dict(getattr(tree, f.name)) for f in dataclasses.fields(tree)}
    return list(tree) if isinstance(tree, list | tuple) else tree


def parse_value(key: str, text: str, kind: type, choices: tuple, item: type = str) -> Any:
    """``text`` as a value of a field of type ``kind`` (one-line error naming ``key``); a list
    is comma-separated items of type ``item``."""
    if kind is list:
        parts = [part.strip() for part in text.split(",")]
        return [parse_value(key, part, item, ()) for part in parts if part]
    if kind is bool:
        if text.lower() not in TRUE + FALSE:
            raise UserError(f"{key} must be true or false, got {text!r}")
        return text.lower() in TRUE
    try:
        value = kind(text)
    except ValueError:
        raise UserError(f"{key} must be of type {kind.__name__}, got {text!r}") from None
    if choices and value not in choices:
        raise UserError(f"{key} must be one of {', '.join(choices)}, got {text!r}")
    return value


def get(tree: Any, key: str) -> Any:
    """The value at dotted ``key`` of ``tree``."""
    for part in key.split("."):
        tree = getattr(tree, part)
    return tree


def override(tree: T, changes: dict[str, Any]) -> T:
    """A copy of ``tree`` with dotted ``changes`` applied; strings are parsed to the field's type
    and every section touched is checked again. Unknown keys are one-line errors."""
    known = keys(type(tree))
    nested: dict[str, Any] = {}
    for key, value in changes.items():
        if key not in known:
            close = [k for k in known if k.rsplit(".", 1)[-1] == key.rsplit(".", 1)[-1]]
            hint = f"; did you mean {' or '.join(close)}?" if close else ""
            raise UserError(f"unknown configuration key {key!r}{hint}")
        kind, choices = field_kind(*known[key])
        if isinstance(value, str):
            item = item_kind(*known[key]) if kind is list else str
            value = parse_value(key, value, kind, choices, item)
        head, _, rest = key.partition(".")
        nested.setdefault(head, {})
        if rest:
            nested[head][rest] = value
        else:
            nested[head] = value
    values = {}
    for head, value in nested.items():
        if not isinstance(value, dict):
            values[head] = value
            continue
        try:
            values[head] = override(getattr(tree, head), value)
        except UserError as err:  # name the field by its dotted key: "adapt.lr must be ..."
            field_name = str(err).split(" ", 1)[0].split(".", 1)[0]
            ours = field_name in {k.split(".", 1)[0] for k in value}
            raise UserError(f"{head}.{err}" if ours else str(err)) from None
    return dataclasses.replace(tree, **values) if values else tree


def from_dict(cls: type[T], document: dict[str, Any]) -> T:
    """A section (with its sub-sections) from a dict such as a run's ``config.json`` holds;
    fields the dict lacks keep their defaults, unknown keys are one-line errors."""
    if hasattr(cls, "from_dict"):
        return cls.from_dict(document)
    values = {}
    for name, value in document.items():
        if name not in {f.name for f in dataclasses.fields(cls)}:
            raise UserError(f"unknown key {name!r} in a {cls.__name__}")
        kind, _ = field_kind(cls, name)
        values[name] = from_dict(kind, value) if dataclasses.is_dataclass(kind) else value
    return cls(**values)


def parse_sets(items: list[str]) -> dict[str, str]:
    """``KEY=VALUE`` strings (``--set``) as a dict of dotted keys to unparsed values."""
    out = {}
    for item in items:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise UserError(f"bad --set {item!r}: expected SECTION.FIELD=VALUE")
        out[key.strip().replace("-", "_")] = value.strip()
    return out


def add_section_options(
    parser: argparse.ArgumentParser, root: type, key: str, prefix: str = "", skip=()
) -> None:
    """One option per leaf field of the section at dotted ``key`` of ``root`` (sub-sections are
    added by their own call): ``--{prefix}{field}``; its value lands in ``args`` under the dotted
    key and is absent unless given, so that profiles and ``--set`` apply beneath it."""
    section = root
    for part in key.split("."):
        section = field_kind(section, part)[0]
    defaults = section()
    group = parser.add_argument_group(f"{key} options")
    for name, owner in leaves(section).items():
        kind, choices = field_kind(owner, name)
        if dataclasses.is_dataclass(kind) or name in skip:
            continue
        flag = "--" + (prefix + name).replace("_", "-")
        default = getattr(defaults, name)
        common = dict(dest=f"{key}.{name}", default=argparse.SUPPRESS)
        help_text = f"{field_docs(owner).get(name, '')} (default: {_shown(default)!r})"
        if kind is bool:
            action = argparse.BooleanOptionalAction
            group.add_argument(flag, action=action, help=help_text, **common)
        else:
            meta = None if choices else name.upper()
            group.add_argument(
                flag,
                type=str if kind is list else kind,
                choices=choices or None,
                metavar=meta,
                help=help_text,
                **common,
            )


def _shown(value: Any) -> Any:
    """A default as the command line writes it (a list comma-separated)."""
    return ",".join(map(str, value)) if isinstance(value, list) else value


def given(args: argparse.Namespace) -> dict[str, Any]:
    """The dotted-key options that were given on the command line."""
    return {k: v for k, v in vars(args).items() if "." in k}


def describe(root: type, tree: Any) -> str:
    """Every dotted key of ``root`` with its value in ``tree`` and its docstring (for --help)."""
    lines = []
    for key, (section, name) in keys(root).items():
        lines.append(f"{key} = {_shown(get(tree, key))!r}: {field_docs(section).get(name, '')}")
    return "; ".join(lines)
