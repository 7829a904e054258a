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
