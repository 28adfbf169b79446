"""CoDrift against its baselines under one CPU-scale protocol, on locally generated OGBench data.

    python benchmarks/compare_agents.py --dataset-dir /tmp/bench-data --dataset-episodes 100

Every agent x task x seed is one `codrift.train.train(TrainConfig(...))` run with the same data,
network sizes, batch size, learning rate, step budget and evaluation schedule (`PROTOCOL`, overridable
by flags); agent-specific weights are each agent's defaults plus the task table's (discount, q_agg,
FQL's alpha for FQL, its conversion for CoDrift). Runs already finished in --output-dir are read back,
not repeated, so an interrupted comparison continues where it stopped. Results: a markdown table
(success mean +- std over seeds of the OGBench score, the mean of the last three evaluations; final
evaluation; wall time; update steps/s) and a JSON file with every run's raw numbers.

The paper's protocol (1M steps, 4x512, batch 256, 50 episodes x 10 evaluations) takes about a day
per run on a 2-core CPU; this one is sized so that the default grid (5 agents x 2 tasks x 2 seeds)
finishes in about an hour on a shared 2-core machine. CoDrift's update with K = 8 is the slowest, and
evaluation on puzzle (500-step episodes) costs about as much as training there.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import shlex
import sys
import time
from pathlib import Path

import numpy as np

from codrift.config import TrainConfig
from codrift.records import write_json_atomic
from codrift.train import run_dir_of, train

AGENTS = ("codrift", "fql", "rebrac", "iql", "bc")
TASKS = ("cube-single-play-singletask-task2-v0", "puzzle-3x3-play-singletask-task4-v0")


@dataclasses.dataclass(frozen=True)
class Protocol:
    """What every agent gets alike. Hidden dims apply to every network an agent has (actor, flow,
    one-step policy, critics, value); `agent_extra` holds per-agent sizes that have no counterpart
    elsewhere (CoDrift's K)."""

    steps: int = 9_000
    eval_interval: int = 3_000
    eval_episodes: int = 10
    hidden_dims: tuple[int, ...] = (256, 256)
    batch_size: int = 128
    learning_rate: float = 1e-3
    agent_extra: tuple[tuple[str, tuple[tuple[str, object], ...]], ...] = (("codrift", (("num_samples", 8),)),)

    def agent_options(self, agent: str) -> dict[str, object]:
        options: dict[str, object] = {"batch_size": self.batch_size, "learning_rate": self.learning_rate,
                                      "actor_hidden_dims": self.hidden_dims}
        if agent != "bc":  # BC has no critic
            options["critic_hidden_dims"] = self.hidden_dims
        options.update(dict(dict(self.agent_extra).get(agent, ())))
        return options

    def describe(self) -> str:
        extra = "; ".join(f"{a}: " + ", ".join(f"{k}={v}" for k, v in kv) for a, kv in self.agent_extra)
        return (f"{self.steps} gradient steps, evaluation every {self.eval_interval} steps with "
                f"{self.eval_episodes} episodes, every network an MLP of {'x'.join(map(str, self.hidden_dims))} "
                f"(GELU; layer norm in critics/values), batch {self.batch_size}, Adam lr {self.learning_rate}"
                + (f"; {extra}" if extra else ""))


def run_one(protocol: Protocol, agent: str, task: str, seed: int, args: argparse.Namespace) -> dict:
    config = TrainConfig(task=task, agent_name=agent, seed=seed, steps=protocol.steps,
                         eval_interval=protocol.eval_interval, eval_episodes=protocol.eval_episodes,
                         log_interval=protocol.eval_interval, checkpoint_interval=protocol.steps,
                         output_dir=args.output_dir, dataset_dir=args.dataset_dir,
                         dataset_episodes=args.dataset_episodes, progress=False,
                         agent=protocol.agent_options(agent))
    summary_path = run_dir_of(config) / "summary.json"
    if summary_path.exists():
        summary = json.loads(summary_path.read_text())
        if summary["steps"] == protocol.steps and summary.get("update_steps_per_s") is not None:
            return summary  # finished by an earlier invocation
    return json.loads((train(config) / "summary.json").read_text())


def summarise(runs: list[dict], agents: list[str], tasks: list[str]) -> list[dict]:
    rows = []
    for agent in agents:
        for task in tasks:
            mine = [r for r in runs if r["agent"] == agent and r["task"] == task]
            if not mine:
                continue
            scores = np.array([r["score"] for r in mine])
            # Episode return (reward = satisfied subgoals - all subgoals, per step) over the same last
            # three evaluations: partial progress that the success rate cannot show.
            returns = np.array([np.mean([e["return"] for e in r["evaluations"][-3:]]) for r in mine])
            finals = np.array([100 * r["final_success"] for r in mine])
            rows.append({"agent": agent, "task": task, "seeds": len(mine),
                         "score_mean": float(scores.mean()), "score_std": float(scores.std()),
                         "final_mean": float(finals.mean()), "final_std": float(finals.std()),
                         "return_mean": float(returns.mean()), "return_std": float(returns.std()),
                         "wall_time_s": float(np.mean([r["wall_time_s"] for r in mine])),
                         "total_wall_time_s": float(np.sum([r["wall_time_s"] for r in mine])),
                         "update_steps_per_s": float(np.mean([r["update_steps_per_s"] for r in mine]))})
    return rows


def markdown(rows: list[dict], protocol: Protocol, command: str, dataset_note: str) -> str:
    lines = [
        "# CoDrift and baselines at CPU scale",
        "",
        f"Command: `{command}`",
        "",
        f"Protocol (identical for every agent): {protocol.describe()}. Data: {dataset_note}. "
        "Per-task settings from `codrift/tasks.py` (discount, q_agg; FQL's alpha, and CoDrift's "
        "alpha = 2 alpha_FQL / action_dim). Everything else is each agent's default (see its docstring).",
        "",
        "Score = 100 x success averaged over the last three evaluations (OGBench's protocol, at this "
        "small scale); mean +- std over seeds (std over seeds, population). Final = the last evaluation alone. "
        "Wall time per run includes compilation, evaluation and checkpointing; update steps/s counts "
        "training only. Both were measured on a 2-core CPU shared with other jobs, so they are under "
        "contention and only roughly comparable between agents. Return = the mean episode return over the "
        "same last three evaluations (reward = satisfied subgoals - all subgoals each step, so 0 is best; an "
        "episode ends at success or its time limit).",
        "",
        "| agent | task | seeds | score | final | return | wall time / run (s) | update steps/s |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(f"| {r['agent']} | {r['task']} | {r['seeds']} | {r['score_mean']:.1f} +- {r['score_std']:.1f} | "
                     f"{r['final_mean']:.1f} +- {r['final_std']:.1f} | {r['return_mean']:.1f} +- {r['return_std']:.1f} | "
                     f"{r['wall_time_s']:.0f} | {r['update_steps_per_s']:.0f} |")
    total = sum(r["total_wall_time_s"] for r in rows)
    lines += ["", f"Sum of the runs' wall times: {total / 60:.1f} min.", ""]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--agents", nargs="+", default=list(AGENTS))
    parser.add_argument("--tasks", nargs="+", default=list(TASKS))
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1])
    parser.add_argument("--steps", type=int, default=Protocol.steps)
    parser.add_argument("--eval-interval", type=int, default=Protocol.eval_interval)
    parser.add_argument("--eval-episodes", type=int, default=Protocol.eval_episodes)
    parser.add_argument("--hidden-dims", default=",".join(map(str, Protocol.hidden_dims)))
    parser.add_argument("--batch-size", type=int, default=Protocol.batch_size)
    parser.add_argument("--learning-rate", type=float, default=Protocol.learning_rate)
    parser.add_argument("--dataset-dir", required=True, help="where the generated datasets are cached")
    parser.add_argument("--dataset-episodes", type=int, required=True,
                        help="size of the locally generated dataset of every task (generated if absent)")
    parser.add_argument("--output-dir", default="runs/compare")
    parser.add_argument("--results", default="benchmarks/results/comparison.md")
    args = parser.parse_args(argv)

    protocol = Protocol(steps=args.steps, eval_interval=args.eval_interval, eval_episodes=args.eval_episodes,
                        hidden_dims=tuple(int(x) for x in args.hidden_dims.split(",")), batch_size=args.batch_size,
                        learning_rate=args.learning_rate)
    command = "python benchmarks/compare_agents.py " + " ".join(shlex.quote(a) for a in (argv or sys.argv[1:]))
    dataset_note = (f"{args.dataset_episodes} oracle episodes per task generated locally "
                    f"(`codrift/data/generate.py`, dataset seed 0; training on the train file, validation file "
                    f"for validation metrics), not the official 1M-transition files")
    results = Path(args.results)
    results.parent.mkdir(parents=True, exist_ok=True)
    raw_path = results.with_suffix(".json")
    runs = []
    # Seeds outermost, so that an interrupted comparison still has every agent on every task.
    for seed in args.seeds:
        for task in args.tasks:
            for agent in args.agents:
                t0 = time.time()
                summary = run_one(protocol, agent, task, seed, args)
                runs.append(summary)
                print(f"{agent:>8} {task} seed {seed}: score {summary['score']:.1f}, final "
                      f"{summary['final_success']:.2f}, {summary['update_steps_per_s']:.0f} steps/s, "
                      f"{time.time() - t0:.0f} s", flush=True)
                rows = summarise(runs, args.agents, args.tasks)
                write_json_atomic(raw_path, {"command": command, "protocol": dataclasses.asdict(protocol),
                                             "dataset": dataset_note, "rows": rows, "runs": runs})
                text = markdown(rows, protocol, command, dataset_note)
                tmp = results.with_suffix(".md.tmp")
                tmp.write_text(text)
                tmp.replace(results)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
