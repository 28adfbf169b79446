"""The task registry: every benchmark task by its standard name, with the settings it trains under.

This module is data. Each row of the tables below becomes one `TaskSpec`; nothing else in the
package hard-codes per-task settings. Sources, all collected in `shared/notes/benchmark-facts.md`:
FQL's published flags (seohongpark/fql, commit 719d044) for discount, Q aggregation, alpha, steps
and evaluation interval; OGBench (seohongpark/ogbench 1.2.1) for episode lengths and default tasks;
D4RL's `infos.py` for the reference returns of the normalized score.

`fql_alpha` is FQL's weight. Each agent maps it onto its own scale (`alpha_from_fql` on the agent
class): CoDrift uses 2 * alpha_FQL / action_dim, our derivation (README), not a published value.
Values marked in `notes` are our own choice where no source gives one.
"""

from __future__ import annotations

import dataclasses
import difflib
from typing import Any, Literal

Suite = Literal["ogbench", "ogbench-pixel", "d4rl-antmaze", "d4rl-adroit", "ogbench-extra"]
Setting = Literal["offline", "offline-to-online"]
ScoreKind = Literal["success", "d4rl_normalized"]


@dataclasses.dataclass(frozen=True)
class TaskSpec:
    name: str  # the standard name users type: cube-single-play-singletask-task2-v0, pen-human-v1
    suite: Suite
    setting: Setting
    dataset: str  # OGBench dataset name, or the Minari dataset id for D4RL
    env_id: str  # gymnasium id of the evaluation environment
    episode_length: int  # evaluation time limit
    discount: float
    q_agg: Literal["mean", "min"]
    fql_alpha: float
    steps: int  # offline gradient steps
    eval_interval: int
    score_kind: ScoreKind  # success: 100 x success rate; d4rl_normalized: 100 x (R - min) / (max - min)
    online_steps: int = 0  # environment steps of the online phase (offline-to-online only)
    reference_min: float | None = None  # D4RL reference returns of the normalized score
    reference_max: float | None = None
    d4rl_name: str | None = None  # the original D4RL dataset (hdf5 files from the `d4rl` package)
    in_paper: bool = True  # False for tasks we support beyond the paper's benchmark
    notes: str = ""

    @property
    def visual(self) -> bool:
        return self.suite == "ogbench-pixel"

    @property
    def score_protocol(self) -> str:
        if self.suite.startswith("d4rl"):
            kind = "D4RL normalized return x100" if self.score_kind == "d4rl_normalized" else "success rate x100"
            return f"{kind} of the final evaluation (FQL's D4RL protocol)"
        return "100 x mean success of the last 3 evaluations (FQL's OGBench protocol)"


# --- OGBench state-based single tasks: (dataset prefix, discount, q_agg, FQL alpha, episode length)
_OGBENCH_STATE = [
    ("antmaze-large-navigate", 0.99, "min", 10.0, 1000),
    ("antmaze-giant-navigate", 0.995, "min", 10.0, 1000),
    ("humanoidmaze-medium-navigate", 0.995, "mean", 30.0, 2000),
    ("humanoidmaze-large-navigate", 0.995, "mean", 30.0, 2000),
    ("antsoccer-arena-navigate", 0.995, "mean", 10.0, 1000),
    ("cube-single-play", 0.99, "mean", 300.0, 200),
    ("cube-double-play", 0.99, "mean", 300.0, 500),
    ("scene-play", 0.99, "mean", 300.0, 750),
    ("puzzle-3x3-play", 0.99, "mean", 1000.0, 500),
    ("puzzle-4x4-play", 0.99, "mean", 1000.0, 500),
]

# Pointmaze needs no trained expert to generate its data, so it can run end to end on a machine
# without downloads. Not in the paper; settings follow antmaze-large (our choice).
_OGBENCH_EXTRA = [
    ("pointmaze-medium-navigate", 0.99, "mean", 10.0, 1000),
    ("pointmaze-large-navigate", 0.99, "mean", 10.0, 1000),
]

# --- OGBench pixel tasks (task1 only): (dataset prefix, FQL alpha, episode length)
_OGBENCH_PIXEL = [
    ("visual-cube-single-play", 300.0, 200),
    ("visual-cube-double-play", 100.0, 500),
    ("visual-scene-play", 100.0, 750),
    ("visual-puzzle-3x3-play", 300.0, 500),
    ("visual-puzzle-4x4-play", 300.0, 500),
]

# --- D4RL AntMaze: (D4RL name, Minari id, gymnasium-robotics env, FQL alpha, episode length). The env ids
#     are those Minari's generation script collected each dataset in (play: the fixed-goal maze, diverse:
#     the _Diverse_GR one); evaluation uses Minari's fixed start/goal map (codrift/envs/d4rl_envs.py).
_D4RL_ANTMAZE = [
    ("antmaze-umaze-v2", "D4RL/antmaze/umaze-v1", "AntMaze_UMaze-v4", 10.0, 700),
    ("antmaze-umaze-diverse-v2", "D4RL/antmaze/umaze-diverse-v1", "AntMaze_UMaze-v4", 10.0, 700),
    ("antmaze-medium-play-v2", "D4RL/antmaze/medium-play-v1", "AntMaze_Medium-v4", 10.0, 1000),
    ("antmaze-medium-diverse-v2", "D4RL/antmaze/medium-diverse-v1", "AntMaze_Medium_Diverse_GR-v4", 10.0, 1000),
    ("antmaze-large-play-v2", "D4RL/antmaze/large-play-v1", "AntMaze_Large-v4", 3.0, 1000),
    ("antmaze-large-diverse-v2", "D4RL/antmaze/large-diverse-v1", "AntMaze_Large_Diverse_GR-v4", 3.0, 1000),
]

# --- D4RL Adroit: (environment, gymnasium-robotics env, episode length, reference min, max,
#     FQL alpha for human / cloned / expert)
_D4RL_ADROIT = [
    ("pen", "AdroitHandPen-v1", 100, 96.262799, 3076.8331017826877, (10000.0, 10000.0, 3000.0)),
    ("door", "AdroitHandDoor-v1", 200, -56.512833, 2880.5693087298737, (30000.0, 30000.0, 30000.0)),
    ("hammer", "AdroitHandHammer-v1", 200, -274.856578, 12794.134825156867, (30000.0, 10000.0, 30000.0)),
    ("relocate", "AdroitHandRelocate-v1", 200, -6.425911, 4233.877797728884, (10000.0, 30000.0, 30000.0)),
]

# --- Offline-to-online (1M offline + 1M online steps): task name -> (discount, q_agg, FQL alpha)
_ONLINE = {
    "humanoidmaze-medium-navigate-singletask-v0": (0.995, "mean", 100.0),
    "antsoccer-arena-navigate-singletask-v0": (0.995, "mean", 30.0),
    "cube-double-play-singletask-v0": (0.99, "mean", 300.0),
    "scene-play-singletask-v0": (0.99, "mean", 300.0),
    "puzzle-4x4-play-singletask-v0": (0.99, "mean", 1000.0),
    "antmaze-umaze-v2": (0.99, "mean", 10.0),
    "antmaze-umaze-diverse-v2": (0.99, "mean", 10.0),
    "antmaze-medium-play-v2": (0.99, "mean", 10.0),
    "antmaze-medium-diverse-v2": (0.99, "mean", 10.0),
    "antmaze-large-play-v2": (0.99, "mean", 3.0),
    "antmaze-large-diverse-v2": (0.99, "mean", 3.0),
    "pen-cloned-v1": (0.99, "min", 1000.0),
    "door-cloned-v1": (0.99, "min", 1000.0),
    "hammer-cloned-v1": (0.99, "min", 1000.0),
    "relocate-cloned-v1": (0.99, "min", 10000.0),
}

OGBENCH_STEPS, PIXEL_STEPS, D4RL_STEPS, ONLINE_STEPS, EVAL_INTERVAL = 1_000_000, 500_000, 500_000, 1_000_000, 100_000


def _ogbench_row(prefix: str, task: str, suite: Suite, discount: float, q_agg: str, alpha: float, length: int,
                 steps: int, in_paper: bool = True, notes: str = "") -> TaskSpec:
    env = prefix.removesuffix("-play").removesuffix("-navigate")
    return TaskSpec(
        name=f"{prefix}-singletask-{task}v0", suite=suite, setting="offline", dataset=f"{prefix}-v0",
        env_id=f"{env}-singletask-{task}v0", episode_length=length, discount=discount, q_agg=q_agg,
        fql_alpha=alpha, steps=steps, eval_interval=EVAL_INTERVAL, score_kind="success",
        in_paper=in_paper, notes=notes,
    )


def _build() -> tuple[TaskSpec, ...]:
    rows: list[TaskSpec] = []
    for prefix, discount, q_agg, alpha, length in _OGBENCH_STATE:
        rows += [_ogbench_row(prefix, f"task{n}-", "ogbench", discount, q_agg, alpha, length, OGBENCH_STEPS)
                 for n in range(1, 6)]
    for prefix, discount, q_agg, alpha, length in _OGBENCH_EXTRA:
        rows += [_ogbench_row(prefix, f"task{n}-", "ogbench-extra", discount, q_agg, alpha, length, OGBENCH_STEPS,
                              in_paper=False, notes="not in the paper; settings copied from antmaze (our choice)")
                 for n in range(1, 6)]
    for prefix, alpha, length in _OGBENCH_PIXEL:
        rows.append(_ogbench_row(prefix, "task1-", "ogbench-pixel", 0.99, "mean", alpha, length, PIXEL_STEPS))
    for name, minari_id, env_id, alpha, length in _D4RL_ANTMAZE:
        rows.append(TaskSpec(
            name=name, suite="d4rl-antmaze", setting="offline", dataset=minari_id, env_id=env_id,
            episode_length=length, discount=0.99, q_agg="mean", fql_alpha=alpha, steps=D4RL_STEPS,
            eval_interval=EVAL_INTERVAL, score_kind="success", d4rl_name=name,
            notes="gymnasium-robotics maze coordinates differ from the original D4RL envs",
        ))
    for env, env_id, length, ref_min, ref_max, alphas in _D4RL_ADROIT:
        for kind, alpha in zip(("human", "cloned", "expert"), alphas):
            rows.append(TaskSpec(
                name=f"{env}-{kind}-v1", suite="d4rl-adroit", setting="offline", dataset=f"D4RL/{env}/{kind}-v2",
                env_id=env_id, episode_length=length, discount=0.99, q_agg="min", fql_alpha=alpha,
                steps=D4RL_STEPS, eval_interval=EVAL_INTERVAL, score_kind="d4rl_normalized",
                reference_min=ref_min, reference_max=ref_max, d4rl_name=f"{env}-{kind}-v1",
            ))
    offline = {row.name: row for row in rows}
    for name, (discount, q_agg, alpha) in _ONLINE.items():
        if name in offline:
            base = offline[name]
        else:  # OGBench default-task names (`...-singletask-v0`) are not in the per-task list
            prefix = name.removesuffix("-singletask-v0")
            state = next(r for r in _OGBENCH_STATE if r[0] == prefix)
            base = _ogbench_row(prefix, "", "ogbench", discount, q_agg, alpha, state[4], ONLINE_STEPS)
        rows.append(dataclasses.replace(
            base, setting="offline-to-online", discount=discount, q_agg=q_agg, fql_alpha=alpha,
            steps=ONLINE_STEPS, online_steps=ONLINE_STEPS,
        ))
    return tuple(rows)


TASKS: tuple[TaskSpec, ...] = _build()


def list_tasks(suite: str | None = None, setting: str | None = None, include_extra: bool = True) -> list[TaskSpec]:
    return [t for t in TASKS if (suite is None or t.suite == suite) and (setting is None or t.setting == setting)
            and (include_extra or t.in_paper)]


def get_task(name: str, setting: Setting = "offline") -> TaskSpec:
    """The registry row of `name`; unknown names raise with the closest known ones."""
    for task in TASKS:
        if task.name == name and task.setting == setting:
            return task
    names = sorted({t.name for t in TASKS if t.setting == setting})
    close = difflib.get_close_matches(name, names, n=3)
    other = [t for t in TASKS if t.name == name]
    hint = f" it is registered for the {other[0].setting} setting only;" if other else ""
    raise ValueError(
        f"unknown task {name!r} for the {setting} setting:{hint}"
        + (f" did you mean {', '.join(close)}?" if close else "")
        + " `codrift tasks` lists every registered task"
    )


def task_overrides(task: TaskSpec, config_cls: type, agent_cls: type, action_dim: int) -> dict[str, Any]:
    """The settings the table fixes for this agent on `task` (only fields its config has)."""
    known = {f.name for f in dataclasses.fields(config_cls)}
    values: dict[str, Any] = {"discount": task.discount, "q_agg": task.q_agg}
    alpha_from_fql = getattr(agent_cls, "alpha_from_fql", None)
    if alpha_from_fql is not None:
        values["alpha"] = alpha_from_fql(task.fql_alpha, action_dim)
    if task.visual:
        values["encoder"] = "impala_small"  # FQL's pixel setting: one IMPALA-small encoder per network
    return {k: v for k, v in values.items() if k in known}


def resolve_agent_config(agent_cls: type, task: TaskSpec, action_dim: int, user: dict[str, Any]):
    """Defaults, then the task table, then what the user set explicitly (which always wins)."""
    config_cls = agent_cls.config_class
    known = {f.name for f in dataclasses.fields(config_cls)}
    unknown = sorted(set(user) - known)
    if unknown:
        raise ValueError(f"unknown option(s) {unknown} for {config_cls.__name__}; known: {sorted(known)}")
    user = {k: tuple(v) if isinstance(v, list) else v for k, v in user.items()}
    return config_cls(**{**task_overrides(task, config_cls, agent_cls, action_dim), **user})
