"""The ``demoformer`` command: one subcommand per stage of the pipeline.

The options of a stage are generated from the section of the configuration tree it reads
(``demoformer.config``); ``--profile`` and ``--set SECTION.FIELD=VALUE`` apply beneath them.
Every mistaken input ends with a one-line error naming the problem and exit status 2.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from demoformer.cli_data import cmd_collect, cmd_export, cmd_import, cmd_info
from demoformer.cli_options import COMMANDS, Parser, command, config_options, resolved_config
from demoformer.config import Config
from demoformer.config.args import describe
from demoformer.envs.gl import choose_gl_backend
from demoformer.errors import UserError
from demoformer.io.atomic import DiskFullError, is_disk_full


@command
def cmd_tasks(p: argparse.ArgumentParser) -> None:
    """Print the task catalog, or one transfer setting's task lists."""
    p.add_argument("--setting", help="print this setting's train / validation / test lists")

    def run(args) -> None:
        from demoformer.envs.catalog import CATEGORY_OF, ROLES, TASKS, get_setting, settings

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

    p.set_defaults(handler=run)


command(cmd_collect)


@command
def cmd_expert(p: argparse.ArgumentParser) -> None:
    """Learned PPO experts: train one per task (``train``), or summarise a folder (``info``)."""
    sub = p.add_subparsers(dest="expert_command", required=True, parser_class=Parser)
    train = sub.add_parser(
        "train",
        help="train PPO experts, one per task (resumable)",
        description="Train one PPO expert per task (Stable-Baselines3), resumable.",
    )
    train.add_argument("--tasks", required=True, help="task names, categories, SETTING:ROLE, all")
    train.add_argument("--out", type=Path, required=True, help="experts folder")
    config_options(train, [("ppo", ""), ("parallel", "")])
    info = sub.add_parser("info", help="per task: timesteps, success rate, wall time")
    info.add_argument("experts", type=Path, help="experts folder")
    info.add_argument("--json", action="store_true", help="print JSON instead of a table")
    info.add_argument("--curves", action="store_true", help="also each periodic evaluation")
    info.add_argument("--plot", type=Path, default=None, help="write the curves as this PNG")

    def run_train(args) -> None:
        from demoformer.envs.catalog import resolve_tasks
        from demoformer.experts.ppo.train import format_experts, train_experts

        config = resolved_config(args)
        tasks = resolve_tasks(args.tasks)
        summaries = train_experts(tasks, args.out, config.ppo, config.parallel)
        print(format_experts([summaries[t] for t in tasks if t in summaries]))

    def run_info(args) -> None:
        from demoformer.experts.ppo.train import experts_info, format_experts

        rows = experts_info(args.experts, args.curves or args.plot is not None)
        if args.plot:
            from demoformer.reproduce.figures import expert_curves

            expert_curves(rows, args.plot)
            print(f"curves written to {args.plot}")
        if args.json:
            print(json.dumps(rows, indent=2))
            return
        print(format_experts(rows))
        for row in rows if args.curves else []:
            points = " ".join(f"{c['timesteps']:,}:{c['success']:.0%}" for c in row["curve"])
            print(f"{row['task']} selection success by timesteps: {points}")

    train.set_defaults(handler=run_train)
    info.set_defaults(handler=run_info)


for _builder in (cmd_info, cmd_import, cmd_export):
    command(_builder)


@command
def cmd_train(p: argparse.ArgumentParser) -> None:
    """Pre-train a policy: Reptile, multi-task, or plain training on given tasks."""
    sections = [("pretrain", ""), ("pretrain.reptile", ""), ("pretrain.validation", "val-")]
    config_options(p, [*sections, ("policy", ""), ("runtime", "")], preset=True)

    def run(args) -> None:
        from demoformer.evaluation.validation import success_validator
        from demoformer.training.pretrain import train

        config = resolved_config(args)
        out = train(config, validation_success=success_validator(config))
        print(f"pre-trained run written to {out}")

    p.set_defaults(handler=run)


@command
def cmd_finetune(p: argparse.ArgumentParser) -> None:
    """Fine-tune a pre-trained (or randomly initialised) policy on K demonstrations."""
    config_options(p, [("adapt", ""), ("policy", ""), ("runtime", "")], preset=True)

    def run(args) -> None:
        from demoformer.training.finetune import finetune

        print(f"fine-tuned run written to {finetune(resolved_config(args))}")

    p.set_defaults(handler=run)


@command
def cmd_evaluate(p: argparse.ArgumentParser) -> None:
    """Evaluate a fine-tuned run on simulated episodes: success rate, return, videos."""
    p.add_argument("--run", type=Path, required=True, help="fine-tuned run folder")
    p.add_argument("--task", default=None, help="task to run (default: the run's own task)")
    p.add_argument("--out", type=Path, default=None, help="folder for eval.json (default: --run)")
    config_options(p, [("eval", ""), ("runtime", "")])

    def run(args) -> None:
        from demoformer.envs.catalog import resolve_tasks
        from demoformer.evaluation.evaluate import evaluate, format_table
        from demoformer.io.atomic import read_json
        from demoformer.policies.checkpoint import POLICY_FILE

        task = args.task
        if task is None:
            task = read_json(args.run / POLICY_FILE).get("metadata", {}).get("task") or ""
        config = resolved_config(args)
        result = evaluate(args.run, resolve_tasks(task)[0], config.eval, out=args.out or args.run,
                          device=config.runtime.device)  # fmt: skip
        print(format_table(result))

    p.set_defaults(handler=run)


@command
def cmd_reproduce(p: argparse.ArgumentParser) -> None:
    """Reproduce the paper's figures: the whole grid, resumable, local or on Ray."""
    p.add_argument("--out", type=Path, required=True, help="results folder")
    config_options(p, [("grid", ""), ("parallel", "")])
    p.epilog = "configuration (--set KEY=VALUE; quick values): " + describe(Config, Config())

    def run(args) -> None:
        from demoformer.reproduce.run import reproduce

        out = reproduce(args.out, resolved_config(args), args.profile)
        print(f"results, figures and REPORT.md written to {out}")

    p.set_defaults(handler=run)


@command
def cmd_report(p: argparse.ArgumentParser) -> None:
    """Write figures, tables and REPORT.md from a results folder (or from several, merged)."""
    p.add_argument("results", type=Path, help="folder holding results.csv (with --merge: to write)")
    p.add_argument(
        "--merge",
        type=Path,
        nargs="+",
        metavar="RUN",
        default=[],
        help="reproductions of one configuration run in parts (e.g. one setting a folder): "
        "merge their results, episodes and learning curves into RESULTS",
    )
    p.add_argument(
        "--readme",
        type=Path,
        metavar="FILE",
        help="also write the summary table with readable labels into the Markdown FILE, between "
        "its <!-- results:begin --> and <!-- results:end --> markers (the README's headline)",
    )

    def run(args) -> None:
        from demoformer.reproduce.headline import readme_parts, update_readme

        if args.readme:
            readme_parts(args.readme)  # a FILE without the markers fails before any writing
        if args.merge:
            from demoformer.io.lock import folder_lock
            from demoformer.reproduce.merge import merge_runs

            with folder_lock(args.results, "report"):
                print(f"report written to {merge_runs(args.results, args.merge)}")
        else:
            from demoformer.reproduce.report import write_report

            print(f"report written to {write_report(args.results)}")
        if args.readme:
            print(f"headline written to {update_readme(args.readme, args.results)}")

    p.set_defaults(handler=run)


def build_parser(only: str | None = None) -> argparse.ArgumentParser:
    """The top-level parser with every registered subcommand; with ``only``, just that one's
    options are built (some import torch: ``demoformer tasks`` need not wait for it)."""
    parser = Parser(prog="demoformer", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=Parser)
    for name, builder in COMMANDS.items():
        p = sub.add_parser(name, help=builder.__doc__, description=builder.__doc__)
        if only is None or name == only:
            builder(p)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script; returns the exit status."""
    choose_gl_backend()
    try:
        argv = sys.argv[1:] if argv is None else argv
        chosen = next((a for a in argv if not a.startswith("-")), "")
        args = build_parser(chosen if chosen in COMMANDS else None).parse_args(argv)
        args.handler(args)
    except UserError as err:
        print(f"demoformer: error: {err}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        sys.stderr.close()
        return 0
    except Exception as err:  # a full disk met outside the atomic writes (logs, TensorBoard)
        if not is_disk_full(err):
            raise
        where = getattr(err, "filename", None) or "a file"
        print(f"demoformer: error: {DiskFullError(where)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("demoformer: interrupted; finished work is saved, re-run to resume", file=sys.stderr)
        return 130
    return 0


if __name__ == "__main__":
    sys.exit(main())
