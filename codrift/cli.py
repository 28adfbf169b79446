"""`codrift` command line: train, eval, tasks, data generate."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import typing
from pathlib import Path

from codrift.agents import AGENTS, get_agent
from codrift.config import DEMO_CONFIG, TrainConfig
from codrift.tasks import Suite

SUITES = list(typing.get_args(Suite))
from codrift.pixels import RenderingError


def _agent_option_type(config_cls: type, field: dataclasses.Field):
    hint = typing.get_type_hints(config_cls)[field.name]
    if hint is bool:
        return lambda s: {"true": True, "1": True, "false": False, "0": False}[s.lower()]
    if typing.get_origin(hint) is tuple:
        return lambda s: tuple(int(x) for x in s.split(",") if x)
    if typing.get_origin(hint) is typing.Literal:
        return str
    if typing.get_origin(hint) is not None:  # Optional[...] and other unions: the first concrete type
        return next(a for a in typing.get_args(hint) if a is not type(None))
    return hint


def _add_agent_options(parser: argparse.ArgumentParser, agent_name: str) -> None:
    config_cls = get_agent(agent_name).config_class
    group = parser.add_argument_group(f"{agent_name} options (default: the task table, then {config_cls.__name__})")
    for field in dataclasses.fields(config_cls):
        flag = "--" + field.name.replace("_", "-")
        group.add_argument(flag, dest=f"agent.{field.name}", type=_agent_option_type(config_cls, field), default=None,
                           metavar=field.name.upper(), help=f"default {field.default}")


def _selected_agent(argv: list[str]) -> str:
    """The `--agent` value, read before the full parse because each agent has its own options."""
    pre = argparse.ArgumentParser(add_help=False)
    pre.add_argument("--agent", default="codrift")
    name = pre.parse_known_args(argv)[0].agent
    return name if name in AGENTS else "codrift"  # an unknown name fails in the full parse


def _train(args: argparse.Namespace) -> int:
    from codrift.train import train

    agent = {k.removeprefix("agent."): v for k, v in vars(args).items() if k.startswith("agent.") and v is not None}
    base = DEMO_CONFIG if args.task is None else TrainConfig(task=args.task)
    # The demo's network sizes suit every agent; its CoDrift-only options (num_samples) are dropped for others.
    known = {f.name for f in dataclasses.fields(get_agent(args.agent).config_class)}
    base = base.replace(agent={k: v for k, v in base.agent.items() if k in known})
    changes = {name: getattr(args, name) for name in ("seed", "steps", "online_steps", "eval_interval",
                                                       "eval_episodes", "log_interval", "checkpoint_interval",
                                                       "output_dir", "run_name", "dataset_dir", "dataset_episodes",
                                                       "setting", "online_sampling", "online_capacity")
               if getattr(args, name) is not None}
    changes["agent_name"] = args.agent
    if args.no_progress:
        changes["progress"] = False
    config = base.replace(agent={**base.agent, **agent}, **changes)
    if args.task is None:
        print(f"No --task given: running the embedded demo ({config.task}, {config.steps} steps, "
              f"{config.dataset_episodes} locally generated episodes).")
    run_dir = train(config)
    summary = json.loads((run_dir / "summary.json").read_text())
    for row in summary["evaluations"]:
        print(f"step {row['step']:>8}: success {row['success']:.3f} over {int(row['episodes'])} episodes")
    score = "n/a (no evaluation)" if summary["score"] is None else f"{summary['score']:.1f}"
    print(f"score {score}  ({summary['score_protocol']})")
    rate = summary["update_steps_per_s"]
    wall = f"wall time {summary['wall_time_s']:.0f} s"
    if summary.get("online_steps"):
        offline, online = ("n/a" if summary[k] is None else f"{summary[k]:.1f}"
                           for k in ("offline_score", "online_score"))
        online_rate = summary["online_steps_per_s"]
        print(f"offline score {offline} -> online score {online} ({summary['steps']} offline, "
              f"{summary['online_steps']} online steps)")
        print(wall + (f", {rate:.1f} offline update steps/s" if rate is not None else "")
              + (f", {online_rate:.1f} online steps/s" if online_rate is not None else " (nothing left to train)"))
    else:
        print(wall + (f", {rate:.1f} update steps/s" if rate is not None
                      else " (already trained to --steps; nothing to do)"))
    print(f"run directory: {run_dir}")
    return 0


def _eval(args: argparse.Namespace) -> int:
    from codrift.data.sources import make_eval_env
    from codrift.evaluation import evaluate
    from codrift.records import write_json_atomic
    from codrift.tasks import get_task
    from codrift.train import load_run, make_policy

    agent, step, resolved = load_run(args.run_dir, args.step)
    task = get_task(resolved["train"]["task"], resolved["train"]["setting"])
    result = evaluate(make_policy(agent, args.seed), make_eval_env(task, resolved["train"].get("dataset_dir")),
                      args.episodes, seed=args.seed, task=task)
    result.update(task=task.name, checkpoint_step=step)
    out = Path(args.run_dir) / f"eval-step{step}-seed{args.seed}.json"
    write_json_atomic(out, result)
    print(json.dumps(result, indent=2))
    print(f"written to {out}")
    return 0


def _generate(args: argparse.Namespace) -> int:
    from codrift.data.generate import generate_dataset, generation_record_path
    from codrift.data.ogbench_data import default_dataset_dir, generated_dataset_dir

    out = args.out
    if out is None and args.policy == "random":
        # Placeholder data never goes where official files live; this is where --dataset-episodes finds it.
        out = generated_dataset_dir(default_dataset_dir(), args.dataset, args.episodes, args.seed, placeholder=True)
    elif out is None:
        out = default_dataset_dir()
    path = generate_dataset(args.dataset, out, num_episodes=args.episodes, seed=args.seed,
                            episode_steps=args.episode_steps, policy=args.policy)
    record = json.loads(generation_record_path(path).read_text())
    print(f"wrote {path} and {path.with_name(path.stem + '-val.npz')}")
    print(f"{record['env_steps']} env steps in {record['seconds']:.1f} s ({record['env_steps_per_s']:.1f} steps/s), "
          f"policy: {record['policy']}")
    if not record["benchmark_data"]:
        print(f"NOTE: {record['source']}")
    return 0


def _tasks(args: argparse.Namespace) -> int:
    from codrift.tasks import list_tasks

    rows = list_tasks(args.suite, args.setting, include_extra=not args.paper_only)
    if not rows:
        print(f"no task matches suite={args.suite!r} setting={args.setting!r}", file=sys.stderr)
        return 2
    columns = ("name", "suite", "setting", "discount", "q_agg", "fql_alpha", "steps", "online_steps",
               "eval_interval", "episode_length", "score_kind")
    table = [[str(getattr(row, c)) for c in columns] for row in rows]
    widths = [max(len(c), *(len(r[i]) for r in table)) for i, c in enumerate(columns)]
    print("  ".join(c.ljust(w) for c, w in zip(columns, widths)))
    for r in table:
        print("  ".join(v.ljust(w) for v, w in zip(r, widths)))
    print(f"{len(rows)} task(s)")
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from codrift.sweeps import parse_seeds, sweep_commands

    extra = args.train_args[1:] if args.train_args[:1] == ["--"] else args.train_args
    commands = sweep_commands(args.suite, args.setting, parse_seeds(args.seeds), args.agent, extra, args.task)
    print("\n".join(commands))
    return 0


def _report(args: argparse.Namespace) -> int:
    from codrift.records import write_json_atomic
    from codrift.reporting import aggregate, collect_summaries, markdown_table

    rows = aggregate(collect_summaries(args.runs))
    if not rows:
        print(f"no finished run with a score below {args.runs}", file=sys.stderr)
        return 2
    print(markdown_table(rows))
    if args.json:
        write_json_atomic(args.json, rows)
    return 0


def build_parser(agent_name: str = "codrift") -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="codrift", description="Compositional drifting policies for offline RL.")
    commands = parser.add_subparsers(dest="command", required=True)

    train = commands.add_parser("train", help="train on a registered task (no task: the demo)")
    train.add_argument("--task", help="e.g. cube-single-play-singletask-task2-v0 (`codrift tasks` lists them); "
                       "omitted: the embedded demo")
    train.add_argument("--agent", choices=sorted(AGENTS), default="codrift")
    train.add_argument("--setting", choices=["offline", "offline-to-online"],
                       help="which registry row of the task to use (default: offline)")
    train.add_argument("--seed", type=int)
    train.add_argument("--steps", type=int, help="offline gradient steps (default: the task table)")
    train.add_argument("--online-steps", type=int, help="environment steps after the offline phase")
    train.add_argument("--online-sampling", choices=["uniform", "balanced"],
                       help="online batches: uniform over the buffer, or half offline / half online "
                       "(default: the agent's; uniform for codrift, balanced for rlpd)")
    train.add_argument("--online-capacity", type=int,
                       help="online transitions kept; the oldest online ones go first, offline data is never "
                       "evicted (default: --online-steps, i.e. nothing is evicted)")
    train.add_argument("--eval-interval", type=int)
    train.add_argument("--eval-episodes", type=int)
    train.add_argument("--log-interval", type=int)
    train.add_argument("--checkpoint-interval", type=int)
    train.add_argument("--output-dir", help="root of run directories (default: runs)")
    train.add_argument("--run-name", help="run directory below --output-dir")
    train.add_argument("--dataset-dir", help="where datasets are found or stored (default: ~/.ogbench/data; "
                       "D4RL: a Minari datasets folder, default $MINARI_DATASETS_PATH or ~/.minari/datasets, or an "
                       "original D4RL .hdf5 file)")
    train.add_argument("--dataset-episodes", type=int,
                       help="generate this many oracle episodes locally instead of using the official dataset")
    train.add_argument("--no-progress", action="store_true")
    _add_agent_options(train, agent_name)
    train.set_defaults(func=_train)

    ev = commands.add_parser("eval", help="evaluate a run's checkpoint in the environment")
    ev.add_argument("run_dir")
    ev.add_argument("--step", type=int, help="checkpoint step (default: latest)")
    ev.add_argument("--episodes", type=int, default=50)
    ev.add_argument("--seed", type=int, default=0)
    ev.set_defaults(func=_eval)

    tasks = commands.add_parser("tasks", help="list the task registry")
    tasks.add_argument("--suite", choices=SUITES)
    tasks.add_argument("--setting", choices=["offline", "offline-to-online"])
    tasks.add_argument("--paper-only", action="store_true", help="hide the tasks we add beyond the paper's")
    tasks.set_defaults(func=_tasks)

    sweep = commands.add_parser("sweep", help="print one `codrift train` command per task and seed (for job arrays)")
    sweep.add_argument("--suite", choices=SUITES,
                       help="default: every task of the paper for the setting")
    sweep.add_argument("--task", action="append", help="only these tasks (repeatable)")
    sweep.add_argument("--setting", choices=["offline", "offline-to-online"], default="offline")
    sweep.add_argument("--seeds", default="0-7", help="e.g. 0-7 (default) or 0,1,2")
    sweep.add_argument("--agent", choices=sorted(AGENTS), default="codrift")
    sweep.add_argument("train_args", nargs=argparse.REMAINDER, help="after --: flags added to every command")
    sweep.set_defaults(func=_sweep)

    report = commands.add_parser("report", help="table of finished runs (score mean +- std over seeds)")
    report.add_argument("runs", help="folder holding run directories (searched recursively)")
    report.add_argument("--json", help="also write the rows to this JSON file")
    report.set_defaults(func=_report)

    data = commands.add_parser("data", help="datasets")
    data_commands = data.add_subparsers(dest="data_command", required=True)
    gen = data_commands.add_parser(
        "generate", help="generate an OGBench dataset locally: manipulation (state or visual-) with the oracles, "
                         "pointmaze navigate with the subgoal oracle")
    gen.add_argument("dataset", help="e.g. cube-single-play-v0, puzzle-3x3-noisy-v0, visual-cube-single-play-v0, "
                                     "pointmaze-large-navigate-v0")
    gen.add_argument("--episodes", type=int, default=1000, help="training episodes (official: 1000)")
    gen.add_argument("--episode-steps", type=int, default=1001, help="steps per episode (official: 1001)")
    gen.add_argument("--seed", type=int, default=0)
    gen.add_argument("--policy", choices=["oracle", "random"],
                     help="navigate datasets: oracle (pointmaze; default) or random (placeholder files for pipeline "
                          "tests of antmaze/humanoidmaze/antsoccer, marked as NOT benchmark data)")
    gen.add_argument("--out", help="output folder (default: ~/.ogbench/data; random-policy placeholders: the "
                                   "generated/ folder that --dataset-episodes reads)")
    gen.set_defaults(func=_generate)
    return parser


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    args = build_parser(_selected_agent(argv)).parse_args(argv)
    try:
        return args.func(args)
    except (ValueError, FileNotFoundError, FloatingPointError, RenderingError) as error:
        print(f"codrift: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
