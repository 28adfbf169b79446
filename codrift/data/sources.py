"""One entry point from a registry row to (environment, train data, validation data), whatever
the suite: OGBench files (official or generated here) or D4RL data."""

from __future__ import annotations

import dataclasses
import os
from pathlib import Path
from typing import Any

from codrift.data.dataset import Dataset
from codrift.tasks import TaskSpec


@dataclasses.dataclass
class LoadedTask:
    env: Any
    train: Dataset
    val: Dataset
    dataset_path: Path


def _frame_stack(task: TaskSpec) -> int:
    from codrift.pixels import FRAME_STACK

    return FRAME_STACK if task.visual else 1


def make_eval_env(task: TaskSpec, dataset_dir: str | os.PathLike | None = None):
    """The environment a task is evaluated in (no dataset, no network). For D4RL, `dataset_dir`
    pointing at an original D4RL file selects the original environment."""
    if task.suite.startswith("ogbench"):
        from codrift.data.ogbench_data import make_env, parse_task

        return make_env(parse_task(task.name), frame_stack=_frame_stack(task))
    if task.suite.startswith("d4rl"):
        from codrift.data.d4rl_data import make_env

        return make_env(task, dataset_dir)
    raise ValueError(f"no environment support for suite {task.suite!r} yet")


def load_benchmark(task: TaskSpec, dataset_dir: str | os.PathLike | None = None, dataset_episodes: int | None = None,
                   dataset_seed: int = 0, env=None) -> LoadedTask:
    """Find (or generate, or download) the task's data, relabel it for the task and load it."""
    if task.suite.startswith("ogbench"):
        from codrift.data.ogbench_data import ensure_dataset, load_task, parse_task

        og_task = parse_task(task.name)
        path = ensure_dataset(og_task.dataset, dataset_dir, dataset_episodes, dataset_seed)
        env, train, val = load_task(og_task, path, env, frame_stack=_frame_stack(task))
        return LoadedTask(env, train, val, path)
    if task.suite.startswith("d4rl"):
        from codrift.data.d4rl_data import load_d4rl

        if dataset_episodes is not None:
            raise ValueError(f"{task.name}: --dataset-episodes generates OGBench data; D4RL tasks read a Minari "
                             "dataset or an original D4RL file (see --dataset-dir)")
        env, train, val, path = load_d4rl(task, dataset_dir, env)
        return LoadedTask(env, train, val, path)
    raise ValueError(f"no data support for suite {task.suite!r} yet")
