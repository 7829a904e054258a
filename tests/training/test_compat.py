"""The one compatibility rule: a run folder whose saved configuration lacks a field (or holds
it where an older layout did) resumes as if the field had been saved at its default."""

from __future__ import annotations

import json

from demoformer.config import Config
from demoformer.config.args import as_dict
from demoformer.config.compat import SCHEMA_VERSION, load, migrate, normalize
from demoformer.training.pretrain import train


def test_a_run_missing_a_field_in_its_config_resumes_to_the_same_weights(
    toys, toy_data, tmp_path, monkeypatch
):
    whole = train(toys.pretrain_config(toy_data, tmp_path / "a", method="multitask"),
                  progress_bar=False)  # fmt: skip
    toys.die_after(monkeypatch, 9)  # after the checkpoint at step 6
    config = toys.pretrain_config(toy_data, tmp_path / "b", method="multitask")
    try:
        train(config, progress_bar=False)
    except toys.Interrupt:
        pass
    monkeypatch.undo()
    path = tmp_path / "b" / "config.json"
    saved = json.loads(path.read_text())
    assert saved["schema_version"] == SCHEMA_VERSION
    del saved["pretrain"]["obs_noise"], saved["pretrain"]["validation"]["criterion"]
    del saved["pretrain"]["translate"], saved["pretrain"]["demo_dropout"]
    del saved["schema_version"], saved["runtime"]  # as the first layout saved it
    saved["pretrain"]["device"] = "cpu"
    path.write_text(json.dumps(saved))
    resumed = train(config.override({"pretrain.resume": True}), progress_bar=False)
    assert toys.same(toys.weights(whole), toys.weights(resumed))


def test_older_trees_migrate_moved_fields_and_comma_lists():
    old = as_dict(Config())
    del old["runtime"]
    old["eval"]["device"] = old["adapt"]["device"] = "auto"
    old["grid"] |= {"ks": "1,2", "seeds": "0", "arms": "reptile:lstm", "settings": "ml10"}
    tree = load(old, Config)
    assert tree.runtime.device == "auto" and tree.grid.ks == [1, 2] and tree.grid.seeds == [0]
    assert tree.grid.arms == ["reptile:lstm"] and tree.grid.settings == ["ml10"]
    assert "device" not in migrate(old)["eval"]
    new = Config().override({"runtime.device": "auto", "grid.ks": "1,2", "grid.seeds": "0",
                             "grid.arms": "reptile:lstm", "grid.settings": "ml10"})  # fmt: skip
    assert normalize(old, Config) == normalize(as_dict(new), Config)


def test_version_3_validation_options_move_to_the_test_time_specs():
    validation = {"lr": 5e-4, "max_steps": 40, "criterion": "success"}
    run = {"schema_version": 3, "kind": "pretrain", "adapt": {"method": "adam"},
           "pretrain": {"batch_size": 4, "grad_clip": 0.5, "validation": validation}}  # fmt: skip
    tree = migrate(run)
    assert tree["adapt"] == dict(method="adam", lr=5e-4, batch_size=4, grad_clip=0.5)
    assert tree["eval"] == dict(demo_select="seed", max_steps=40, full_return=False, seed=0)
    assert tree["pretrain"]["validation"] == {"criterion": "success"}
    whole = as_dict(Config().override({"adapt.lr": 3e-4}))  # a reproduction's tree
    whole["schema_version"] = 3
    whole["pretrain"]["validation"] |= {"lr": 5e-4, "max_steps": 40}
    assert load(whole, Config) == Config().override({"adapt.lr": 3e-4})


def test_validation_fine_tunes_by_the_adapt_spec_for_its_own_steps():
    from demoformer.training.pretrain import validation_spec

    config = Config().override({"adapt.lr": 3e-4, "adapt.batch_size": 8, "adapt.steps": 500,
                                "adapt.obs_noise": 0.1, "adapt.translate": 0.05,
                                "pretrain.validation.steps": 7})  # fmt: skip
    spec = validation_spec(config)
    assert (spec.lr, spec.batch_size, spec.steps, spec.obs_noise) == (3e-4, 8, 7, 0.0)
    assert spec.translate == 0.0  # validation is a fixed yardstick: no augmentation
    assert spec.method == config.adapt.method and spec.grad_clip == config.adapt.grad_clip


def test_a_finished_run_is_reused_only_with_the_options_it_was_trained_with(
    toys, toy_data, tmp_path
):
    import shutil

    import pytest

    from demoformer.errors import UserError

    config = toys.pretrain_config(toy_data, tmp_path / "a", method="multitask")
    train(config, progress_bar=False)
    again = config.override({"pretrain.resume": True})
    assert train(again, progress_bar=False) == tmp_path / "a"  # the same options: reused
    with pytest.raises(UserError, match=r"other options \(pretrain\.lr, pretrain\.steps\)"):
        train(again.override({"pretrain.lr": 0.5, "pretrain.steps": 7}), progress_bar=False)
    shutil.copytree(
        tmp_path / "a", tmp_path / "linked"
    )  # elsewhere: its paths differ, not what it learned
    linked = again.override({"pretrain.out": str(tmp_path / "linked")})
    assert train(linked, progress_bar=False) == tmp_path / "linked"
    with pytest.raises(UserError, match=r"policy\.d_model"):
        train(linked.override({"policy.d_model": 8}), progress_bar=False)
