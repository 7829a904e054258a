"""Training options: observation-noise augmentation (seeded, training steps only, off in eval
mode) and leave-one-out early stopping of fine-tuning (the argmin of the mean held-out curve,
then plain fine-tuning for that many steps), early stopping of pre-training on validation
success (with scripted validators). Toy demonstrations on disk, no simulator."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest
import torch

from demoformer.cli import main
from demoformer.config import AdaptConfig, Config, PolicyConfig, PretrainConfig
from demoformer.data.pairs import collate_pairs
from demoformer.data.store import Demo, normalization_stats, task_file, write_task_file
from demoformer.errors import UserError
from demoformer.io.tensors import load_tensors
from demoformer.policies import build_policy
from demoformer.policies.base import STD_FLOOR
from demoformer.reproduce import run as run_module
from demoformer.reproduce.grid import cell_config
from demoformer.training import loo as loo_module
from demoformer.training import pretrain as pretrain_module
from demoformer.training.adapt import adapt
from demoformer.training.augment import add_obs_noise, noise_generator
from demoformer.training.early_stopping import EarlyStopping
from demoformer.training.fewshot import FewShotPolicy
from demoformer.training.finetune import without_default_adapt_options
from demoformer.training.loo import eval_points, loo_steps
from demoformer.training.pretrain import train, without_default_later_options

POLICY = PolicyConfig(d_model=16, n_heads=2, d_ff=32, max_demo_tokens=8)
TASKS = ("reach-v3", "button-press-v3", "button-press-wall-v3", "door-unlock-v3")
"""reach-to-pick-place's two reach train tasks and its two validation tasks."""
TINY = {"policy.d_model": 16, "policy.n_heads": 2, "policy.d_ff": 32, "policy.max_demo_tokens": 8}


def toy_demos(seed: int, count: int = 4, task: str = "push-v3") -> list[Demo]:
    """Demonstrations of 5-15 steps whose actions are one fixed function of the observation."""
    rng = np.random.default_rng(seed)
    weights = rng.normal(size=(39, 4)).astype(np.float32) / 6
    demos = []
    for i in range(count):
        obs = rng.normal(size=(int(rng.integers(5, 16)), 39)).astype(np.float32)
        demos.append(Demo(obs, np.tanh(obs @ weights), np.zeros(len(obs), np.float32), i, task))
    return demos


@pytest.fixture(scope="module")
def toy_data(tmp_path_factory):
    """A dataset folder of four toy demonstrations of each of ``TASKS``."""
    root = tmp_path_factory.mktemp("toy")
    for i, task in enumerate(TASKS):
        write_task_file(task_file(root, task), task, toy_demos(i, task=task), {})
    return root


def pretrain_config(data, out, **pretrain) -> Config:
    """A seconds-long pre-training on the toy reach tasks, validated on the two others."""
    values = {"pretrain.data": str(data), "pretrain.out": str(out), "pretrain.steps": 12,
              "pretrain.setting": "reach-to-pick-place", "pretrain.tasks": ",".join(TASKS[:2]),
              "pretrain.eval_every": 6, "pretrain.validation.demos": 2,
              "pretrain.validation.heldout": 2, "pretrain.validation.steps": 2,
              "pretrain.batch_size": 4, "pretrain.reptile.inner_batch_size": 4,
              "pretrain.reptile.inner_steps": 3, **TINY}  # fmt: skip
    return Config().override(values | {f"pretrain.{k}": v for k, v in pretrain.items()})


def weights(run) -> dict[str, torch.Tensor]:
    return load_tensors(run / "model.safetensors")


def same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def adapted(obs_noise: float, seed: int = 0, dropout: float = 0.0) -> torch.nn.Module:
    """A fresh tiny policy (torch seed 0) fine-tuned 6 steps on toy demonstrations."""
    torch.manual_seed(0)
    policy = build_policy(dataclasses.replace(POLICY, dropout=dropout))
    adapt(policy, toy_demos(0), np.random.default_rng(seed), steps=6, lr=3e-3, batch_size=4,
          grad_clip=1.0, obs_noise=obs_noise)  # fmt: skip
    return policy


def test_obs_noise_moves_real_steps_by_sigma_normalised_and_is_off_in_eval_or_at_zero():
    policy = build_policy(POLICY).train()
    policy.set_normalization(np.zeros(39), np.linspace(0.1, 3.0, 39))
    batch = collate_pairs([(m, n) for m in toy_demos(1, 8) for n in toy_demos(2, 3)])
    generator = noise_generator("cpu", 0)
    state = generator.get_state()
    assert add_obs_noise(policy, batch, 0.0, generator) is batch
    assert add_obs_noise(policy.eval(), batch, 0.5, generator) is batch
    assert torch.equal(generator.get_state(), state)  # nothing drawn
    noisy = add_obs_noise(policy.train(), batch, 0.5, generator)
    for obs, clean, mask in ((noisy.obs, batch.obs, batch.mask),
                             (noisy.demo_obs, batch.demo_obs, batch.demo_mask)):  # fmt: skip
        z = (obs - clean) / policy.obs_std
        assert torch.equal(obs[~mask], clean[~mask])  # padding untouched
        assert float(z[mask].std()) == pytest.approx(0.5, rel=0.1)
    assert torch.equal(noisy.actions, batch.actions) and not torch.equal(noisy.obs, batch.obs)


def test_adapt_with_obs_noise_is_seeded_and_differs_from_clean():
    noisy, again, clean = adapted(0.3), adapted(0.3), adapted(0.0)
    assert same(noisy.state_dict(), again.state_dict())
    assert not same(noisy.state_dict(), clean.state_dict())
    assert not same(adapted(0.3, seed=1).state_dict(), noisy.state_dict())


def test_policy_trained_with_noise_acts_deterministically():
    policy = adapted(0.3)
    demo = toy_demos(5)[0]
    runs = []
    for _ in range(2):
        policy.reset([demo], batch=1)
        runs.append(np.stack([policy.act(o[None])[0] for o in demo.obs]))
    np.testing.assert_array_equal(runs[0], runs[1])
    batch = collate_pairs([(demo, demo)])
    outputs = [policy(batch.demo_obs, batch.demo_actions, batch.demo_mask, batch.obs, batch.mask)
               for _ in range(2)]  # fmt: skip
    assert not policy.training and torch.equal(outputs[0], outputs[1])


@pytest.mark.parametrize("method", ["multitask", "reptile"])
def test_pretraining_with_obs_noise_is_seeded_and_differs_from_clean(method, toy_data, tmp_path):
    runs = {}
    for name, noise in (("a", 0.2), ("b", 0.2), ("clean", 0.0)):
        config = pretrain_config(toy_data, tmp_path / name, method=method, obs_noise=noise)
        runs[name] = train(config, progress_bar=False)
    assert same(weights(runs["a"]), weights(runs["b"]))
    assert not same(weights(runs["a"]), weights(runs["clean"]))
    saved = [json.loads((runs[n] / "config.json").read_text())["pretrain"] for n in ("a", "clean")]
    assert saved[0]["obs_noise"] == 0.2 and "obs_noise" not in saved[1]


class Interrupt(Exception):
    pass


def die_after(monkeypatch, steps: int) -> None:
    """Make pre-training's optimizer raise ``Interrupt`` after ``steps`` steps, as a kill would
    stop it."""
    original, calls = pretrain_module.optimizer_step, []

    def dying_step(*args, **kwargs):
        calls.append(1)
        if len(calls) > steps:
            raise Interrupt
        return original(*args, **kwargs)

    monkeypatch.setattr(pretrain_module, "optimizer_step", dying_step)


def test_pretraining_with_obs_noise_resumes_to_the_same_weights(toy_data, tmp_path, monkeypatch):
    whole = train(pretrain_config(toy_data, tmp_path / "a", obs_noise=0.2, method="multitask"),
                  progress_bar=False)  # fmt: skip
    die_after(monkeypatch, 9)  # after the checkpoint at step 6
    config = pretrain_config(toy_data, tmp_path / "b", obs_noise=0.2, method="multitask")
    with pytest.raises(Interrupt):
        train(config, progress_bar=False)
    monkeypatch.undo()
    resumed = train(config.override({"pretrain.resume": True}), progress_bar=False)
    assert same(weights(whole), weights(resumed))


def test_loo_chooses_the_argmin_of_the_curve_averaged_over_folds(monkeypatch):
    folds = [[4.0, 1.0, 3.0, 3.0], [4.0, 3.0, 1.5, 3.0], [4.0, 3.0, 1.5, 3.0]]
    losses = iter(loss for fold in folds for loss in fold)  # fold 0 alone would pick step 10
    monkeypatch.setattr(loo_module, "pairs_loss", lambda policy, pairs: next(losses))
    policy = build_policy(POLICY)
    before = {k: v.clone() for k, v in policy.state_dict().items()}
    best, curve = loo_steps(policy, toy_demos(0, 3), 0, steps=25, eval_every=10, lr=1e-3,
                            batch_size=4, grad_clip=1.0)  # fmt: skip
    assert [c["step"] for c in curve] == [0, 10, 20, 25] == eval_points(25, 10)
    assert [c["loss"] for c in curve] == pytest.approx(np.mean(folds, axis=0))
    assert best == 20 == curve[int(np.argmin([c["loss"] for c in curve]))]["step"]
    assert same(policy.state_dict(), before)  # the folds fine-tune copies


def test_loo_fine_tunes_like_plain_adapt_for_the_chosen_steps():
    demos = toy_demos(3, 3)

    def policy() -> FewShotPolicy:
        torch.manual_seed(0)  # dropout: the folds must leave torch's generator as it was
        return FewShotPolicy(build_policy(dataclasses.replace(POLICY, dropout=0.1)), task="push-v3")

    stopped = policy()
    options = dict(lr=3e-3, batch_size=4, seed=2, obs_noise=0.1)
    stopped.adapt(demos, 12, early_stop="loo", eval_every=4, **options)
    record = stopped.metadata["early_stop"]
    losses = [c["loss"] for c in record["curve"]]
    assert record["steps"] == stopped.metadata["steps"] == 4 * int(np.argmin(losses))
    assert record["folds"] == 3 and len(losses) == 4
    plain = policy()
    plain.adapt(demos, record["steps"], **options)
    assert same(stopped.module.state_dict(), plain.module.state_dict())
    assert "early_stop" not in plain.metadata
    single = policy()
    single.adapt(demos[:1], 5, early_stop="loo", **options)
    assert single.metadata["steps"] == 5 and "K = 1" in single.metadata["early_stop"]["note"]
    with pytest.raises(UserError, match="early_stop"):
        policy().adapt(demos, 5, early_stop="best")


def test_loo_folds_of_a_fresh_policy_normalise_by_their_own_training_demonstrations(monkeypatch):
    demos, seen = toy_demos(4, 3), []

    def loss(policy, pairs) -> float:
        seen.append((policy.obs_mean.clone(), policy.obs_std.clone()))
        return 1.0

    monkeypatch.setattr(loo_module, "pairs_loss", loss)
    fresh = FewShotPolicy.from_config(POLICY)
    fresh.adapt(demos, 4, task="push-v3", early_stop="loo", eval_every=4, batch_size=4)
    for j in range(3):
        mean, std = normalization_stats([d for i, d in enumerate(demos) if i != j])
        assert torch.allclose(seen[2 * j][0], torch.as_tensor(mean))  # step 0 of fold j
        assert torch.allclose(seen[2 * j][1], torch.as_tensor(std).clamp_min(STD_FLOOR))
    everything = torch.as_tensor(normalization_stats(demos)[0])
    assert torch.allclose(fresh.module.obs_mean, everything)  # the final model sees all K
    seen.clear()
    fresh.adapt(demos, 4, early_stop="loo", eval_every=4, batch_size=4)  # not fresh any more
    assert all(torch.equal(mean, fresh.module.obs_mean) for mean, _ in seen)


def test_finetune_cli_takes_both_options_and_records_the_choice(toy_data, tmp_path):
    out = tmp_path / "ft"
    sets = [a for k, v in TINY.items() for a in ("--set", f"{k}={v}")]
    argv = ["finetune", "--init", "random", "--task", "reach-v3", "--num-demos", "3", "--data",
            str(toy_data), "--out", str(out), "--steps", "6", "--obs-noise", "0.1",
            "--early-stop", "loo", "--eval-every", "3", *sets]  # fmt: skip
    assert main(argv) == 0
    config = json.loads((out / "config.json").read_text())["adapt"]
    assert (config["obs_noise"], config["early_stop"], config["eval_every"]) == (0.1, "loo", 3)
    meta = json.loads((out / "policy.json").read_text())["metadata"]
    assert meta["early_stop"]["steps"] == meta["steps"] in (0, 3, 6)
    assert main(["finetune", "--init", "random", "--task", "reach-v3", "--obs-noise", "-1"]) == 2


def test_options_reach_the_grid_cells_and_stay_out_of_config_files_at_defaults():
    config = Config().override({"adapt.early_stop": "loo", "adapt.obs_noise": 0.1})
    cell = cell_config(config, "data", "out", "within-push", "reptile", "transformer", 5, 0,
                       "push-wall-v3")  # fmt: skip
    assert (cell.adapt.early_stop, cell.adapt.obs_noise) == ("loo", 0.1)
    plain = without_default_adapt_options(dataclasses.asdict(AdaptConfig()))
    assert not {"obs_noise", "early_stop", "eval_every"} & set(plain)
    noisy = dataclasses.asdict(AdaptConfig(obs_noise=0.1))
    assert without_default_adapt_options(noisy) == plain | {"obs_noise": 0.1}
    assert "obs_noise" not in without_default_later_options(dataclasses.asdict(PretrainConfig()))
    old = dataclasses.asdict(Config())
    del old["pretrain"]["obs_noise"], old["adapt"]["obs_noise"], old["adapt"]["early_stop"]
    del old["adapt"]["eval_every"]  # a reproduction saved before the options existed resumes
    assert run_module._what(old) == run_module._what(dataclasses.asdict(Config()))
    assert run_module._what(old) != run_module._what(dataclasses.asdict(config))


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


def success_config(data, out, **pretrain) -> Config:
    """A multitask pre-training early-stopped on success (patience off)."""
    config = pretrain_config(data, out, method="multitask", patience=0, **pretrain)
    return config.override({"pretrain.validation.criterion": "success"})


def test_success_criterion_keeps_the_weights_of_the_highest_success(toy_data, tmp_path):
    # per validation (steps 6, 12, 18, 24), the two validation tasks' success: means .25 .75 .5 .5
    success, calls = scripted_success([0.0, 0.5, 1.0, 0.5, 0.5, 0.5, 0.25, 0.75])
    run = train(success_config(toy_data, tmp_path / "long", steps=24), progress_bar=False,
                validation_success=success)  # fmt: skip
    assert calls == [(t, 2) for _ in range(4) for t in TASKS[2:]]
    vals = [r for r in metrics(run) if "val_loss" in r]
    assert [r["val_success"] for r in vals] == [0.25, 0.75, 0.5, 0.5]
    assert vals[1]["val_success_per_task"] == dict(zip(TASKS[2:], [1.0, 0.5], strict=True))
    assert [r["best"] for r in vals] == [True, True, False, False]
    done = metrics(run)[-1]
    assert (done["best_step"], done["best_val_success"]) == (12, 0.75)
    assert done["best_val_loss"] == vals[1]["val_loss"]
    short, _ = scripted_success([0.0, 0.5, 1.0, 0.5])
    at_12 = train(success_config(toy_data, tmp_path / "short", steps=12), progress_bar=False,
                  validation_success=short)  # fmt: skip
    assert same(weights(run), weights(at_12))  # the kept weights are those of step 12
    saved = json.loads((run / "config.json").read_text())["pretrain"]["validation"]
    assert saved["criterion"] == "success" and "episodes" not in saved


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


def test_success_criterion_resumes_to_the_same_run(toy_data, tmp_path, monkeypatch):
    scripted, _ = scripted_success([0.75, 0.75, 0.5, 0.5, 0.5, 0.5])  # best: the first
    seen = {}

    def recording(policy, task, demos) -> float:
        seen[fingerprint(policy, task)] = scripted(policy, task, demos)
        return seen[fingerprint(policy, task)]

    def replay(policy, task, demos) -> float:  # the same success for the same adapted copy
        return seen[fingerprint(policy, task)]

    whole = train(success_config(toy_data, tmp_path / "a", steps=18), progress_bar=False,
                  validation_success=recording)  # fmt: skip
    assert metrics(whole)[-1]["best_step"] == 6
    die_after(monkeypatch, 14)  # after the checkpoint at step 12
    config = success_config(toy_data, tmp_path / "b", steps=18)
    with pytest.raises(Interrupt):
        train(config, progress_bar=False, validation_success=replay)
    monkeypatch.undo()
    resumed = train(config.override({"pretrain.resume": True}), progress_bar=False,
                    validation_success=replay)  # fmt: skip
    assert same(weights(whole), weights(resumed))
    assert (whole / "metrics.jsonl").read_text() == (resumed / "metrics.jsonl").read_text()


def test_success_criterion_without_a_validator_is_a_one_line_error(toy_data, tmp_path):
    with pytest.raises(UserError, match="success validator") as error:
        train(success_config(toy_data, tmp_path / "run"), progress_bar=False)
    assert "\n" not in str(error.value) and not (tmp_path / "run").exists()
    plain = without_default_later_options(dataclasses.asdict(PretrainConfig()))
    assert not {"criterion", "episodes", "max_steps"} & set(plain["validation"])
    old = dataclasses.asdict(Config())
    for name in ("criterion", "episodes", "max_steps"):  # saved before the options existed
        del old["pretrain"]["validation"][name]
    assert run_module._what(old) == run_module._what(dataclasses.asdict(Config()))
    by_success = Config().override({"pretrain.validation.criterion": "success"})
    assert run_module._what(old) != run_module._what(dataclasses.asdict(by_success))
