"""The configuration tree: every field documented, dotted overrides type-checked, profiles as
overrides of the quick defaults, and command-line options generated from the sections."""

from __future__ import annotations

import dataclasses

import pytest

from demoformer.cli import main
from demoformer.config import Config, PolicyConfig
from demoformer.config.args import field_docs, field_kind, keys, override
from demoformer.errors import UserError
from demoformer.policies.presets import preset
from demoformer.reproduce.profiles import PROFILES, build_config


def test_every_field_of_every_section_has_a_docstring():
    sections = {section for section, _ in keys(Config).values()} | {Config}
    for section in sections:
        for f in dataclasses.fields(section):
            assert field_docs(section).get(f.name), f"{section.__name__}.{f.name}"


def test_the_defaults_are_the_quick_profile():
    assert build_config("quick") == Config()
    for name, changes in PROFILES.items():
        assert set(changes) <= set(keys(Config)), name
        assert all(Config().override({k: v}) != Config() for k, v in changes.items()), name


def test_profiles_resolve_to_the_sizes_they_document():
    smoke, paper = build_config("smoke"), build_config("paper")
    assert smoke.pretrain.steps == 8 and smoke.policy.d_model == 32 and smoke.policy.d_ff == 64
    assert smoke.pretrain.reptile.inner_batch_size == smoke.adapt.batch_size == 4
    assert paper.policy == dataclasses.replace(preset("gpu"))
    assert paper.runtime.device == "auto"
    assert paper.adapt.lr == paper.pretrain.lr == 3e-4


def test_overrides_are_type_checked():
    config = override(Config(), {"pretrain.reptile.inner_lr": "3e-4", "eval.full_return": "yes"})
    assert config.pretrain.reptile.inner_lr == 3e-4 and config.eval.full_return is True
    assert Config().pretrain.reptile.inner_lr == 1e-3  # the original is left alone
    for changes, message in (
        ({"pretrain.stepz": 1}, "unknown configuration key 'pretrain.stepz'"),
        ({"steps": 1}, "did you mean pretrain.steps or pretrain.validation.steps"),
        ({"policy.arch": "cnn"}, "policy.arch must be one of transformer, lstm"),
        ({"pretrain.steps": "1.5"}, "pretrain.steps must be of type int"),
        ({"pretrain.steps": 0}, "steps must be at least 1"),
        ({"policy.d_model": 30}, "not divisible by n_heads"),
        ({"grid.arms": "reptile:cnn"}, "bad arm"),
    ):
        with pytest.raises(UserError, match=message):
            override(Config(), changes)
    with pytest.raises(UserError, match="must be a int"):
        PolicyConfig(d_model="64")


@pytest.mark.parametrize(
    "command, section",
    [("train", "pretrain.reptile"), ("finetune", "adapt"), ("evaluate", "eval"),
     ("collect", "collect"), ("reproduce", "grid")],
)  # fmt: skip
def test_options_are_generated_from_the_sections(command, section, capsys):
    with pytest.raises(SystemExit):
        main([command, "--help"])
    text = "".join(capsys.readouterr().out.split())  # help wraps lines, also at hyphens
    for key, (cls, name) in keys(Config).items():
        if key.rsplit(".", 1)[0] == section:
            default = getattr(cls(), name)
            if isinstance(default, list):  # the command line writes a list comma-separated
                default = ",".join(map(str, default))
            flag = "--" + ("val-" if "validation" in key else "") + name.replace("_", "-")
            assert flag in text and f"(default:{default!r})".replace(" ", "") in text, key


def test_set_errors_are_one_line_and_exit_2(tmp_path, capsys):
    argv = ["train", "--data", str(tmp_path), "--out", str(tmp_path / "run")]
    for bad, message in (
        ("pretrain.steps=many", "pretrain.steps must be of type int"),
        ("pretrain.nope=1", "unknown configuration key"),
        ("policy.arch=cnn", "policy.arch must be one of"),
    ):
        assert main([*argv, "--set", bad]) == 2
        err = capsys.readouterr().err.strip()
        assert message in err and len(err.splitlines()) == 1
    assert not (tmp_path / "run").exists()


def test_every_numeric_field_declares_its_range():
    numeric = 0
    for key, (section, name) in keys(Config).items():
        f = next(f for f in dataclasses.fields(section) if f.name == name)
        if field_kind(section, name)[0] in (int, float):
            numeric += 1
            assert "range" in f.metadata, key
    assert numeric > 60


@pytest.mark.parametrize("value", ["-1", "0", "nan"])
def test_one_range_check_refuses_a_learning_rate_outside_its_range(value, capsys):
    argv = ["finetune", "--init", "random", "--task", "reach-v3", "--set", f"adapt.lr={value}"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert len(err.splitlines()) == 1 and "adapt.lr must be greater than 0" in err
