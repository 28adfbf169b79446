"""Run configuration as data: `TrainConfig` fully determines a run (`train(config) -> run dir`)."""

from __future__ import annotations

import dataclasses
from typing import Any


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    task: str = "cube-single-play-singletask-task2-v0"
    seed: int = 0
    steps: int = 1_000_000
    eval_interval: int = 100_000
    eval_episodes: int = 50
    log_interval: int = 5_000
    checkpoint_interval: int = 100_000
    output_dir: str = "runs"
    run_name: str | None = None  # default: <task>/codrift-seed<seed>
    dataset_dir: str | None = None  # default: where OGBench keeps data (~/.ogbench/data)
    # Generate this many oracle episodes locally (cached) instead of using the official file.
    dataset_episodes: int | None = None
    dataset_seed: int = 0
    progress: bool = True
    agent: dict[str, Any] = dataclasses.field(default_factory=dict)  # explicit agent options

    def __post_init__(self) -> None:
        for name in ("steps", "eval_interval", "log_interval", "checkpoint_interval"):
            if getattr(self, name) < 1:
                raise ValueError(f"TrainConfig.{name} must be >= 1, got {getattr(self, name)}")
        if self.eval_episodes < 0:
            raise ValueError(f"TrainConfig.eval_episodes must be >= 0, got {self.eval_episodes}")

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
