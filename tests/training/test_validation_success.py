"""Early stopping of pre-training on closed-loop validation success
(``pretrain.validation.criterion=success``), with scripted validators: the weights of the
highest success are kept, ties go to the loss, a killed run resumes to the same run, and a
missing validator is a one-line error. Toy demonstrations, no simulator."""

from __future__ import annotations

import json

import pytest
import torch

from demoformer.cli import main
from demoformer.config import Config
from demoformer.config.args import as_dict
from demoformer.envs.catalog import PICK_VAL
from demoformer.errors import UserError
from demoformer.reproduce import run as run_module
from demoformer.training.early_stopping import EarlyStopping
from demoformer.training.pretrain import train


def scripted_success(values: list[float]):
    """A validator that returns ``values`` in turn (one per validation task and validation)
    and records the tasks and demonstration counts it was asked about."""
    calls = []

    def success(policy, task, demos) -> float:
        calls.append((task, len(demos)))
        return values[len(calls) - 1]

    return success, calls


def metrics(run) -> list[dict]:
    return [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]


def success_config(toys, data, out, **pretrain) -> Config:
    """A multitask pre-training early-stopped on success (patience off)."""
    config = toys.pretrain_config(data, out, method="multitask", patience=0, **pretrain)
    return config.override({"pretrain.validation.criterion": "success"})


def test_success_criterion_keeps_the_weights_of_the_highest_success(toys, toy_data, tmp_path):
    # per validation (steps 6, 12, 18, 24), the three validation tasks' success: means .25 .75 .5 .5
    success, calls = scripted_success(
        [0.0, 0.25, 0.5, 1.0, 0.5, 0.75, 0.5, 0.5, 0.5, 0.25, 0.75, 0.5]
    )
    run = train(success_config(toys, toy_data, tmp_path / "long", steps=24), progress_bar=False,
                validation_success=success)  # fmt: skip
    assert calls == [(t, 2) for _ in range(4) for t in toys.TASKS[2:]]
    vals = [r for r in metrics(run) if "val_loss" in r]
    assert [r["val_success"] for r in vals] == [0.25, 0.75, 0.5, 0.5]
    per_task = dict(zip(toys.TASKS[2:], [1.0, 0.5, 0.75], strict=True))
    assert vals[1]["val_success_per_task"] == per_task
    assert [r["best"] for r in vals] == [True, True, False, False]
    done = metrics(run)[-1]
    assert (done["best_step"], done["best_val_success"]) == (12, 0.75)
    assert done["best_val_loss"] == vals[1]["val_loss"]
    short, _ = scripted_success([0.0, 0.25, 0.5, 1.0, 0.5, 0.75])
    at_12 = train(success_config(toys, toy_data, tmp_path / "short", steps=12), progress_bar=False,
                  validation_success=short)  # fmt: skip
    assert toys.same(
        toys.weights(run), toys.weights(at_12)
    )  # the kept weights are those of step 12
    saved = json.loads((run / "config.json").read_text())["pretrain"]["validation"]
    assert saved["criterion"] == "success" and saved["episodes"] == 20  # every field is saved


def test_success_ties_are_broken_by_the_loss_and_the_state_round_trips():
    stopper = EarlyStopping(patience=0, criterion="success")
    for step, (loss, success) in enumerate([(1.0, 0.5), (0.5, 0.25), (2.0, 0.5), (0.8, 0.5)]):
        stopper.update(step, loss, {"w": torch.tensor([float(step)])}, success)
    assert [h["best"] for h in stopper.history] == [True, False, False, True]
    assert [h["val_success"] for h in stopper.history] == [0.5, 0.25, 0.5, 0.5]
    assert (stopper.best_step, stopper.best_success, stopper.best_loss) == (3, 0.5, 0.8)
    restored = EarlyStopping(patience=0, criterion="success")
    restored.load_json(json.loads(json.dumps(stopper.to_json())), stopper.best_weights)
    assert not restored.improves(0.9, 0.5) and restored.improves(0.7, 0.5)
    assert "best_success" not in EarlyStopping(patience=0).to_json()


def fingerprint(policy, task: str) -> tuple[str, bytes]:
    """The task and the adapted weights' bytes: equal exactly when a validation is repeated."""
    return task, b"".join(p.detach().numpy().tobytes() for p in policy.parameters())


def test_success_criterion_resumes_to_the_same_run(toys, toy_data, tmp_path, monkeypatch):
    scripted, _ = scripted_success([0.75] * 3 + [0.5] * 6)  # best: the first
    seen = {}

    def recording(policy, task, demos) -> float:
        seen[fingerprint(policy, task)] = scripted(policy, task, demos)
        return seen[fingerprint(policy, task)]

    def replay(policy, task, demos) -> float:  # the same success for the same adapted copy
        return seen[fingerprint(policy, task)]

    whole = train(success_config(toys, toy_data, tmp_path / "a", steps=18), progress_bar=False,
                  validation_success=recording)  # fmt: skip
    assert metrics(whole)[-1]["best_step"] == 6
    toys.die_after(monkeypatch, 14)  # after the checkpoint at step 12
    config = success_config(toys, toy_data, tmp_path / "b", steps=18)
    with pytest.raises(toys.Interrupt):
        train(config, progress_bar=False, validation_success=replay)
    monkeypatch.undo()
    resumed = train(config.override({"pretrain.resume": True}), progress_bar=False,
                    validation_success=replay)  # fmt: skip
    assert toys.same(toys.weights(whole), toys.weights(resumed))
    assert (whole / "metrics.jsonl").read_text() == (resumed / "metrics.jsonl").read_text()


def test_success_criterion_without_a_validator_is_a_one_line_error(toys, toy_data, tmp_path):
    with pytest.raises(UserError, match="success validator") as error:
        train(success_config(toys, toy_data, tmp_path / "run"), progress_bar=False)
    assert "\n" not in str(error.value) and not (tmp_path / "run").exists()
    old = as_dict(Config())
    for name in ("criterion", "episodes"):  # saved before the options existed
        del old["pretrain"]["validation"][name]
    assert run_module._what(old) == run_module._what(as_dict(Config()))
    by_success = Config().override({"pretrain.validation.criterion": "success"})
    assert run_module._what(old) != run_module._what(as_dict(by_success))


@pytest.mark.sim
def test_train_early_stops_on_simulated_validation_success(small_data, tmp_path, tiny_sizes):
    out = tmp_path / "run"
    sets = {**tiny_sizes, "pretrain.steps": 20, "pretrain.eval_every": 10}
    argv = ["train", "--method", "multitask", "--setting", "reach-to-pick-place", "--tasks",
            "reach-v3,button-press-v3", "--data", str(small_data), "--out", str(out),
            "--val-demos", "2", "--val-heldout", "2", "--val-steps", "2", "--batch-size", "8",
            "--val-criterion", "success", "--val-episodes", "2", "--set", "eval.max_steps=15",
            *[a for k, v in sets.items() for a in ("--set", f"{k}={v}")]]  # fmt: skip
    assert main(argv) == 0
    records = [json.loads(x) for x in (out / "metrics.jsonl").read_text().splitlines()]
    vals = [r for r in records if "val_loss" in r]
    assert [r["step"] for r in vals] == [10, 20]
    for r in vals:
        per_task = r["val_success_per_task"]
        assert set(per_task) == set(PICK_VAL)
        assert all(v in (0.0, 0.5, 1.0) for v in per_task.values())  # 2 episodes a task
        assert r["val_success"] == sum(per_task.values()) / len(PICK_VAL)
    best = max(vals, key=lambda r: (r["val_success"], -r["val_loss"]))
    assert records[-1]["best_step"] == best["step"]
    assert records[-1]["best_val_success"] == best["val_success"]
    saved = json.loads((out / "config.json").read_text())  # what its validation used
    assert saved["pretrain"]["validation"]["criterion"] == "success"
    assert saved["eval"] == dict(demo_select="seed", max_steps=15, full_return=False, seed=0)
    assert saved["adapt"] == dict(method="adam", lr=1e-3, batch_size=16, grad_clip=1.0,
                                  condition="one")  # fmt: skip
