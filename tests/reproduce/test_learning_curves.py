"""The report's learning-curve figure, from the validation losses pre-training runs log."""

from __future__ import annotations

import json

from demoformer.reproduce.figures import learning_curves, validation_curves


def test_validation_curves_per_setting_arm_and_seed(tmp_path):
    for arm, scale in (("reptile-transformer", 1.0), ("multitask-transformer", 0.5)):
        for seed in (0, 1):
            run = tmp_path / "pretrain" / "within-push" / arm / f"seed{seed}"
            run.mkdir(parents=True)
            records = [{"step": 10, "loss": 0.9}]
            records += [{"step": s, "val_loss": scale / s, "best": True} for s in (100, 200)]
            records.append({"step": 200, "event": "done"})
            (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in records))
    curves = validation_curves(tmp_path)
    assert set(curves) == {("within-push", "reptile-transformer"),
                           ("within-push", "multitask-transformer")}  # fmt: skip
    assert curves["within-push", "multitask-transformer"][1] == [(100, 0.005), (200, 0.0025)]
    png = tmp_path / "learning_curves.png"
    assert learning_curves(tmp_path, png)
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and png.stat().st_size > 10_000
    assert not learning_curves(tmp_path / "empty", tmp_path / "none.png")
    assert not (tmp_path / "none.png").exists()
