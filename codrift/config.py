"""Run configuration as data: `TrainConfig` fully determines a run (`train(config) -> run dir`)."""

from __future__ import annotations

import dataclasses
from typing import Any


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """`None` means "the task registry's value" (`codrift/tasks.py`); `train` resolves it and saves
    the resolved values in the run's config.json."""

    task: str = "cube-single-play-singletask-task2-v0"
    agent_name: str = "codrift"  # a key of `codrift.agents.AGENTS`
    setting: str = "offline"  # or "offline-to-online" (the registry holds both settings' rows)
    seed: int = 0
    steps: int | None = None  # offline gradient steps (0: no offline phase; needs online steps)
    online_steps: int | None = None  # environment steps after the offline phase (0: none)
    # Online phase (codrift/online.py). Sampling "uniform" over the whole buffer or "balanced"
    # (half offline, half online); None: the agent's choice (uniform for CoDrift, balanced for RLPD).
    online_sampling: str | None = None
    online_capacity: int | None = None  # online rows kept (oldest online evicted first); None: online_steps
    eval_interval: int | None = None
    eval_episodes: int = 50
    log_interval: int = 5_000
    checkpoint_interval: int | None = None  # default: the evaluation interval
    output_dir: str = "runs"
    run_name: str | None = None  # default: <task>/<agent_name>-seed<seed>
    dataset_dir: str | None = None  # default: where OGBench keeps data (~/.ogbench/data)
    # Generate this many oracle episodes locally (cached) instead of using the official file.
    dataset_episodes: int | None = None
    dataset_seed: int = 0
    progress: bool = True
    agent: dict[str, Any] = dataclasses.field(default_factory=dict)  # explicit agent options

    def __post_init__(self) -> None:
        for name in ("eval_interval", "log_interval", "checkpoint_interval", "online_capacity"):
            if getattr(self, name) is not None and getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.steps is not None and self.steps < 0:
            raise ValueError(f"TrainConfig.steps must be >= 0, got {self.steps}")
        if self.online_sampling not in (None, "uniform", "balanced"):
            raise ValueError("TrainConfig.online_sampling must be 'uniform' or 'balanced', "
                             f"got {self.online_sampling!r}")
        if self.online_steps is not None and self.online_steps < 0:
            raise ValueError(f"TrainConfig.online_steps must be >= 0, got {self.online_steps}")
        if self.setting not in ("offline", "offline-to-online"):
            raise ValueError(f"TrainConfig.setting must be 'offline' or 'offline-to-online', got {self.setting!r}")
        if self.eval_episodes < 0:
            raise ValueError(f"TrainConfig.eval_episodes must be >= 0, got {self.eval_episodes}")

    def resolve(self, task) -> "TrainConfig":
        """Fill every `None` schedule value from the registry row `task` (a `TaskSpec`)."""
        steps = task.steps if self.steps is None else self.steps
        online = task.online_steps if self.online_steps is None else self.online_steps
        eval_interval = task.eval_interval if self.eval_interval is None else self.eval_interval
        checkpoint = eval_interval if self.checkpoint_interval is None else self.checkpoint_interval
        if steps == 0 and online == 0:
            raise ValueError(f"{task.name}: 0 offline steps and 0 online steps leave nothing to train; "
                             "pass --steps or --online-steps")
        return self.replace(steps=steps, online_steps=online, eval_interval=eval_interval,
                            checkpoint_interval=checkpoint)

    def replace(self, **changes: Any) -> "TrainConfig":
        return dataclasses.replace(self, **changes)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> "TrainConfig":
        known = {f.name for f in dataclasses.fields(cls)}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"unknown TrainConfig field(s) {unknown}")
        return cls(**data)


# `codrift train` with no task: a CPU-sized run on locally generated scene-play data that
# finishes in well under ten minutes on two cores (README gives its measured figures). Scene task1
# (open drawer and window) was chosen because at this budget cube-single task2 stayed at 0 success
# (3 evaluations up to 6k steps) while scene task1 reached 45% by step 4000.
DEMO_CONFIG = TrainConfig(
    task="scene-play-singletask-task1-v0",
    steps=6_000,
    eval_interval=2_000,
    eval_episodes=20,
    log_interval=500,
    checkpoint_interval=2_000,
    output_dir="runs/demo",
    dataset_episodes=60,
    agent={
        "actor_hidden_dims": (256, 256),
        "critic_hidden_dims": (256, 256),
        "batch_size": 128,
        "num_samples": 8,
        "learning_rate": 1e-3,
    },
)
