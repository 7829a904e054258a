"""The ``demoformer`` command: one subcommand per stage of the pipeline.

Every mistaken input ends with a one-line error naming the problem and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from pathlib import Path

from demoformer.errors import UserError

COMMANDS: dict[str, Callable[[argparse.ArgumentParser], None]] = {}


def command(func: Callable[[argparse.ArgumentParser], None]):
    """Register ``func`` as the builder of the subcommand named after it."""
    COMMANDS[func.__name__.removeprefix("cmd_").replace("_", "-")] = func
    return func


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):
        raise UserError(f"{self.prog}: {message}")


def _positive(value: str) -> int:
    number = int(value)
    if number < 1:
        raise argparse.ArgumentTypeError(f"must be at least 1, got {number}")
    return number


def _non_negative(value: str) -> int:
    number = int(value)
    if number < 0:
        raise argparse.ArgumentTypeError(f"must be at least 0, got {number}")
    return number


@command
def cmd_tasks(p: argparse.ArgumentParser) -> None:
    """Print the task catalog, or one transfer setting's task lists."""
    p.add_argument("--setting", help="print this setting's train / validation / test lists")

    def run(args) -> None:
        from demoformer.tasks import CATEGORY_OF, ROLES, TASKS, get_setting, settings

        if args.setting:
            setting = get_setting(args.setting)
            for role in ROLES:
                tasks = setting.role(role)
                print(f"{role} ({len(tasks)}): {', '.join(tasks)}")
            if setting.note:
                print(f"note: {setting.note}")
            return
        all_settings = settings()
        print(f"{'task':<28} {'category':<11} settings (role)")
        for task in TASKS:
            roles = [
                f"{s.name}:{r}" for s in all_settings.values() for r in ROLES if task in s.role(r)
            ]
            print(f"{task:<28} {CATEGORY_OF[task]:<11} {' '.join(roles)}")

    p.set_defaults(run=run)


@command
def cmd_collect(p: argparse.ArgumentParser) -> None:
    """Collect (or top up) successful scripted-expert demonstrations."""
    p.add_argument(
        "--tasks",
        required=True,
        help="comma-separated task names, categories, SETTING:ROLE, or all",
    )
    p.add_argument("--num-demos", type=int, required=True, help="demonstrations per task")
    p.add_argument("--out", type=Path, required=True, help="dataset folder")
    p.add_argument("--workers", type=int, default=None, help="processes (default: CPU count)")
    p.add_argument("--seed", type=int, default=0, help="collection seed (0-999)")

    def run(args) -> None:
        from demoformer.collect import collect
        from demoformer.tasks import resolve_tasks

        added = collect(
            resolve_tasks(args.tasks), args.num_demos, args.out, args.workers, args.seed
        )
        print(f"added {sum(added.values())} demonstrations to {len(added)} tasks in {args.out}")

    p.set_defaults(run=run)


@command
def cmd_info(p: argparse.ArgumentParser) -> None:
    """Summarise a dataset folder per task."""
    p.add_argument("data", type=Path, help="dataset folder")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")

    def run(args) -> None:
        from demoformer.collect import dataset_info

        rows = dataset_info(args.data)
        if args.json:
            print(json.dumps(rows, indent=2))
            return
        print(f"{'task':<28} {'demos':>6} {'mean len':>9} {'max len':>8} {'expert ok':>10} schema")
        for r in rows:
            print(
                f"{r['task']:<28} {r['demos']:>6} {r['mean_length']:>9.1f} {r['max_length']:>8}"
                f" {r['expert_success']:>10.1%} {r['schema_version']:>6}"
            )

    p.set_defaults(run=run)


@command
def cmd_train(p: argparse.ArgumentParser) -> None:
    """Pre-train a policy: Reptile, multi-task, or plain training on given tasks."""
    from demoformer.config_args import add_dataclass_args
    from demoformer.training.pretrain import TrainConfig

    add_dataclass_args(p, TrainConfig)

    def run(args) -> None:
        from demoformer.config_args import from_args
        from demoformer.training.pretrain import train

        out = train(from_args(TrainConfig, args))
        print(f"pre-trained run written to {out}")

    p.set_defaults(run=run)


@command
def cmd_finetune(p: argparse.ArgumentParser) -> None:
    """Fine-tune a pre-trained (or randomly initialised) policy on K demonstrations."""
    from demoformer.config_args import add_dataclass_args
    from demoformer.training.finetune import FinetuneConfig

    add_dataclass_args(p, FinetuneConfig, required=("task",))

    def run(args) -> None:
        from demoformer.config_args import from_args
        from demoformer.training.finetune import finetune

        out = finetune(from_args(FinetuneConfig, args))
        print(f"fine-tuned run written to {out}")

    p.set_defaults(run=run)


def build_parser() -> argparse.ArgumentParser:
    """The top-level parser with every registered subcommand."""
    parser = _Parser(prog="demoformer", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    for name, builder in COMMANDS.items():
        p = sub.add_parser(
            name,
            help=builder.__doc__,
            description=builder.__doc__,
            formatter_class=argparse.ArgumentDefaultsHelpFormatter,
        )
        builder(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    try:
        args = build_parser().parse_args(argv)
        args.run(args)
    except UserError as err:
        print(f"demoformer: error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        sys.stderr.close()
        return 0
    except KeyboardInterrupt:
        print("demoformer: interrupted; finished work is saved, re-run to resume", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
