"""Validation loss after fine-tuning from a Xavier-uniform initialisation, measured with the
same protocol as the early stopping of a reproduction's Reptile run (within-push, seed 0), to
compare with the pre-trained runs' best validation losses in their metrics.jsonl.

Usage: python examples/validation_losses.py results/quick
"""

import json
import sys

import torch

from demoformer.dataset import DemoDataset, normalization_stats
from demoformer.files import read_json
from demoformer.policies import build_policy
from demoformer.training.early_stopping import ValidationData, validation_loss
from demoformer.training.pretrain import TrainConfig


def main(out: str) -> None:
    run = f"{out}/pretrain/within-push/reptile-transformer/seed0"
    resolved = read_json(f"{run}/config.json")
    config = TrainConfig(
        **{k: v for k, v in resolved.items() if k in TrainConfig.__dataclass_fields__}
    )
    dataset = DemoDataset(config.data)
    train = [d for t in resolved["train_tasks"] for d in dataset.demos(t)[: config.demos_per_task]]
    need = config.val_demos + config.val_heldout
    demos = {t: dataset.demos(t)[:need] for t in resolved["validation_tasks"]}
    validation = ValidationData.split(demos, config.val_demos)
    torch.manual_seed(config.seed)
    policy = build_policy(config.policy_config())
    policy.set_normalization(*normalization_stats(train))
    scratch = build_policy(config.policy_config())
    per_task = validation_loss(policy.state_dict(), scratch, validation, config.adapt_config(), 0)
    print(json.dumps({"init": "random", "val_loss": sum(per_task.values()), "per_task": per_task}))
    for method in ("multitask-transformer", "reptile-transformer", "reptile-lstm"):
        path = f"{out}/pretrain/within-push/{method}/seed0/metrics.jsonl"
        done = [json.loads(line) for line in open(path) if '"event"' in line][-1]
        print(
            json.dumps(
                {"init": method, "val_loss": done["best_val_loss"], "best_step": done["best_step"]}
            )
        )


if __name__ == "__main__":
    main(sys.argv[1])
