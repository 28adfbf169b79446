"""Per-task settings: one table, keyed by dataset prefix, from FQL's published flags.

Source: FQL (seohongpark/fql, commit 719d044) per-dataset discount, Q aggregation and alpha, as
collected in `shared/notes/benchmark-facts.md`. CoDrift's alpha is derived, not published:
alpha = 2 * alpha_FQL / action_dim gives the same behaviour-to-value balance on a particle's
gradient as FQL's (the core issue's derivation); that conversion is our choice.
"""

from __future__ import annotations

import dataclasses
from typing import Any

# dataset prefix -> (discount, q_agg, FQL alpha)
OGBENCH_TASK_TABLE: dict[str, tuple[float, str, float]] = {
    "antmaze-large-navigate": (0.99, "min", 10.0),
    "antmaze-giant-navigate": (0.995, "min", 10.0),
    "humanoidmaze-medium-navigate": (0.995, "mean", 30.0),
    "humanoidmaze-large-navigate": (0.995, "mean", 30.0),
    "antsoccer-arena-navigate": (0.995, "mean", 10.0),
    "cube-single": (0.99, "mean", 300.0),
    "cube-double": (0.99, "mean", 300.0),
    "scene": (0.99, "mean", 300.0),
    "puzzle-3x3": (0.99, "mean", 1000.0),
    "puzzle-4x4": (0.99, "mean", 1000.0),
}


def codrift_alpha(fql_alpha: float, action_dim: int) -> float:
    return 2.0 * fql_alpha / action_dim


def task_overrides(task: str, action_dim: int) -> dict[str, Any]:
    """Agent settings the table fixes for `task` (empty when the task has no entry)."""
    name = task.removeprefix("visual-")
    for prefix, (discount, q_agg, fql_alpha) in OGBENCH_TASK_TABLE.items():
        if name.startswith(prefix):
            return {"discount": discount, "q_agg": q_agg, "alpha": codrift_alpha(fql_alpha, action_dim)}
    return {}


def resolve_agent_config(config_cls, task: str, action_dim: int, user: dict[str, Any]):
    """Defaults, then the task table, then what the user set explicitly (which always wins)."""
    known = {f.name for f in dataclasses.fields(config_cls)}
    unknown = sorted(set(user) - known)
    if unknown:
        raise ValueError(f"unknown agent option(s) {unknown}; known: {sorted(known)}")
    user = {k: tuple(v) if isinstance(v, list) else v for k, v in user.items()}
    values = {**task_overrides(task, action_dim), **user}
    return config_cls(**values)
