"""Agent checkpoints with Orbax: one numbered step folder each, written atomically by Orbax."""

from __future__ import annotations

import os
from pathlib import Path
from typing import TypeVar

import flax.serialization
import orbax.checkpoint as ocp

Agent = TypeVar("Agent")


def _manager(directory: str | os.PathLike, max_to_keep: int | None = 3) -> ocp.CheckpointManager:
    options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True)
    return ocp.CheckpointManager(Path(directory).absolute(), options=options)


def save_checkpoint(directory: str | os.PathLike, step: int, agent, max_to_keep: int | None = 3) -> None:
    with _manager(directory, max_to_keep) as manager:
        manager.save(step, args=ocp.args.StandardSave(flax.serialization.to_state_dict(agent)), force=True)
        manager.wait_until_finished()


def latest_step(directory: str | os.PathLike) -> int | None:
    if not Path(directory).is_dir():
        return None
    with _manager(directory) as manager:
        return manager.latest_step()


def restore_checkpoint(directory: str | os.PathLike, template: Agent, step: int | None = None) -> tuple[Agent, int]:
    """Restore into `template` (an agent built from the run's config); latest step by default."""
    with _manager(directory) as manager:
        step = manager.latest_step() if step is None else step
        if step is None:
            raise FileNotFoundError(f"no checkpoint in {directory}: was the run stopped before its first save?")
        if step not in manager.all_steps():
            raise FileNotFoundError(f"no checkpoint for step {step} in {directory}; have {manager.all_steps()}")
        state = flax.serialization.to_state_dict(template)
        restored = manager.restore(step, args=ocp.args.StandardRestore(state))
    return flax.serialization.from_state_dict(template, restored), step
