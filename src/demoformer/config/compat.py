"""The one compatibility rule for saved configurations (a run's ``config.json``, a
reproduction's ``reproduce.json``): a saved tree, or any part of it, is read at the current
layout by migrating what moved since its ``schema_version`` (absent: 1) and giving every field
it lacks its default. Resuming a run, resuming a reproduction and ``report --merge`` compare
configurations only through ``normalize``, so a field added later never makes an older run
"hold other options"."""

from __future__ import annotations

import dataclasses
from typing import Any

from demoformer.config.args import as_dict, field_kind, from_dict

SCHEMA_VERSION = 4
"""The tree's layout version. 1: devices in ``pretrain``, ``adapt`` and ``eval``; the grid's
lists as comma-separated strings. 2: one ``runtime`` section; the grid's lists as lists.
3: ``policy.inputs`` (a feature map by name) replaces ``policy.relative_features``.
4: validation fine-tunes by the ``adapt`` spec and rolls out by ``eval``'s rollout fields, so
``pretrain.validation.lr`` and ``pretrain.validation.max_steps`` are gone."""

MOVED = {"pretrain.device": "runtime.device", "adapt.device": "runtime.device",
         "eval.device": "runtime.device"}  # fmt: skip
"""Fields moved by version 2: old dotted key -> new dotted key."""
LISTS = {"grid.settings": str, "grid.arms": str, "grid.ks": int, "grid.seeds": int}
"""Fields that version 2 turned from comma-separated strings into lists (of this type)."""


def _pop(tree: dict, key: str) -> tuple[bool, Any]:
    """Remove dotted ``key`` from the nested dict ``tree``: (whether it was there, its value)."""
    *path, name = key.split(".")
    for part in path:
        tree = tree.get(part)
        if not isinstance(tree, dict):
            return False, None
    return (name in tree), tree.pop(name, None)


def _put(tree: dict, key: str, value: Any) -> None:
    """Set dotted ``key`` of the nested dict ``tree`` (creating sections), unless it is set."""
    *path, name = key.split(".")
    for part in path:
        tree = tree.setdefault(part, {})
    tree.setdefault(name, value)


def relative_features_to_inputs(policy: dict[str, Any]) -> None:
    """In place on a policy section: ``relative_features`` (version 2, a bool) becomes
    ``inputs`` absolute+relative (true) or absolute (false)."""
    if "relative_features" in policy:
        flag = policy.pop("relative_features")
        policy.setdefault("inputs", "absolute+relative" if flag else "absolute")


def validation_to_test_time(tree: dict[str, Any]) -> None:
    """In place, version 3 to 4: drop the validation's own learning rate and step limit; a
    pre-training run's ``config.json`` (kind pretrain) records them where version 4 reads
    them (``adapt.lr``, with pre-training's batch size and clipping, which version 3's
    validation used; ``eval.max_steps`` when it validated by success)."""
    pretrain = tree.get("pretrain")
    val = pretrain.get("validation") if isinstance(pretrain, dict) else None
    if not isinstance(val, dict):
        return
    lr, max_steps = val.pop("lr", None), val.pop("max_steps", None)
    if tree.get("kind") != "pretrain":
        return
    used = dict(lr=lr, batch_size=pretrain.get("batch_size"), grad_clip=pretrain.get("grad_clip"))
    adapt = tree.setdefault("adapt", {})
    for key, value in used.items():
        if value is not None:
            adapt.setdefault(key, value)
    if val.get("criterion") == "success" and max_steps is not None:
        tree.setdefault("eval", dict(demo_select="seed", max_steps=max_steps,
                                     full_return=False, seed=0))  # fmt: skip


def migrate(document: dict[str, Any]) -> dict[str, Any]:
    """A saved tree (or part of one) at the current layout; fields it lacks stay absent."""
    tree = {k: _copy(v) for k, v in document.items()}
    if int(tree.get("schema_version", 1)) < 2:
        for old, new in MOVED.items():
            found, value = _pop(tree, old)
            if found:
                _put(tree, new, value)
        for key, kind in LISTS.items():
            section, name = key.split(".")
            value = tree.get(section, {}).get(name)
            if isinstance(value, str):
                tree[section][name] = [kind(v.strip()) for v in value.split(",") if v.strip()]
    if isinstance(tree.get("policy"), dict):
        relative_features_to_inputs(tree["policy"])
    if int(tree.get("schema_version", 1)) < 4:
        validation_to_test_time(tree)
    tree.pop("schema_version", None)
    return tree


def _copy(value: Any) -> Any:
    """A deep copy of nested dicts (leaves shared)."""
    return {k: _copy(v) for k, v in value.items()} if isinstance(value, dict) else value


def normalize(document: dict[str, Any], root: type) -> dict[str, Any]:
    """``document`` (a saved tree or a run's ``config.json``, whose sections are sections of
    dataclass ``root``) migrated, each section present completed with its defaults; keys that
    are not sections of ``root`` (a run's ``kind``, its tasks) are kept as they are."""
    tree = migrate(document)
    sections = {f.name for f in dataclasses.fields(root)}
    out: dict[str, Any] = {}
    for key, value in tree.items():
        kind = field_kind(root, key)[0] if key in sections else None
        if kind is not None and dataclasses.is_dataclass(kind) and isinstance(value, dict):
            out[key] = as_dict(from_dict(kind, value))
        else:
            out[key] = value
    return out


def load(document: dict[str, Any], root: type) -> Any:
    """The tree of dataclass ``root`` that a saved ``document`` describes (fields it lacks at
    their defaults)."""
    return from_dict(root, migrate(document))
