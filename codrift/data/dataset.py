"""Transition datasets held as flat arrays, checked once, sampled uniformly.

Pixel datasets keep single frames plus each row's `episode_starts` and stack frames when a batch is
drawn (`gather_transitions`, also used inside the jitted update chunk), so the stacked copy of the
data never exists in memory."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np


def episode_starts(terminals: np.ndarray) -> np.ndarray:
    """For each row, the row where its trajectory begins; `terminals` is 1 on each trajectory's last row."""
    terminals = np.asarray(terminals) > 0
    rows = np.arange(len(terminals))
    is_start = np.concatenate([[True], terminals[:-1]])
    return np.maximum.accumulate(np.where(is_start, rows, 0)).astype(np.int32)


def gather_transitions(data: dict, idx, frame_stack: int = 1) -> dict:
    """The transitions at rows `idx` (numpy or jax arrays, also under jit).

    With `frame_stack` > 1 observations are the frames of rows idx-(n-1) .. idx on the channel axis,
    rows before the trajectory's start replaced by its first frame; next observations are the same
    stack one step later, so the next observation of row t equals the observation of row t + 1."""
    keys = Dataset.KEYS + (("next_actions",) if "next_actions" in data else ())
    if frame_stack == 1:
        return {k: data[k][idx] for k in keys}
    xp = jnp if isinstance(data["observations"], jax.Array) else np
    starts = data["episode_starts"][idx]
    rows = [xp.maximum(idx - lag, starts) for lag in range(frame_stack - 1, -1, -1)]
    frames = [data["observations"][r] for r in rows]
    batch = {k: data[k][idx] for k in keys if k not in ("observations", "next_observations")}
    batch["observations"] = xp.concatenate(frames, axis=-1)
    batch["next_observations"] = xp.concatenate(frames[1:] + [data["next_observations"][idx]], axis=-1)
    return batch


def next_actions_of(arrays: dict[str, np.ndarray], chunk_rows: int = 4096) -> np.ndarray:
    """The data's action at each transition's next state, for agents whose critic penalises the
    policy's next action against it (ReBRAC). Rows are in episode order, so it is the next row's
    action wherever that row starts at this row's next observation; at an episode's last row no
    data action at s' exists and the row's own action stands in (FQL's loader takes the next
    row's action there, which belongs to another episode)."""
    actions, observations, next_observations = arrays["actions"], arrays["observations"], arrays["next_observations"]
    n = len(actions)
    following = np.concatenate([actions[1:], actions[-1:]], axis=0)
    continues = np.zeros(n, dtype=bool)
    for start in range(0, n - 1, chunk_rows):  # in chunks: pixel observations would need a copy of the data
        stop = min(start + chunk_rows, n - 1)
        same = next_observations[start:stop] == observations[start + 1:stop + 1]
        continues[start:stop] = same.reshape(stop - start, -1).all(axis=-1)
    return np.where(continues.reshape(-1, *([1] * (actions.ndim - 1))), following, actions)


@dataclasses.dataclass(frozen=True)
class Dataset:
    """Arrays with one row per transition: observations, actions, rewards, masks, next_observations;
    `next_actions` where an agent needs them (`with_next_actions`), and `episode_starts` where frames
    are stacked at sampling time."""

    KEYS = ("observations", "actions", "rewards", "masks", "next_observations")

    arrays: dict[str, np.ndarray]
    frame_stack: int = 1

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], source: str = "dataset", frame_stack: int = 1) -> "Dataset":
        missing = [k for k in cls.KEYS if k not in arrays]
        if missing:
            raise ValueError(f"{source}: missing {missing}; a transition dataset needs {list(cls.KEYS)}")
        if frame_stack < 1:
            raise ValueError(f"{source}: frame_stack must be >= 1, got {frame_stack}")
        keys = cls.KEYS + (("episode_starts",) if frame_stack > 1 else ())
        if frame_stack > 1 and "episode_starts" not in arrays:
            raise ValueError(f"{source}: stacking frames needs 'episode_starts' (see `episode_starts(terminals)`)")
        n = len(arrays["observations"])
        for key in keys:
            value = arrays[key]
            if len(value) != n:
                raise ValueError(f"{source}: '{key}' has {len(value)} rows, 'observations' has {n}")
            if np.issubdtype(value.dtype, np.floating) and not np.all(np.isfinite(value)):
                raise ValueError(f"{source}: '{key}' contains NaN or inf; clean the data before training")
        for key in ("rewards", "masks"):
            if arrays[key].ndim != 1:
                raise ValueError(f"{source}: '{key}' must have shape (N,), got {arrays[key].shape}")
        if arrays["observations"].shape != arrays["next_observations"].shape:
            raise ValueError(f"{source}: observations and next_observations differ in shape")
        if n == 0:
            raise ValueError(f"{source}: no transitions")
        kept = {k: np.asarray(arrays[k]) for k in keys}
        if "next_actions" in arrays:
            kept["next_actions"] = np.asarray(arrays["next_actions"])
            if kept["next_actions"].shape != kept["actions"].shape:
                raise ValueError(f"{source}: next_actions and actions differ in shape")
        return cls(kept, frame_stack)

    def with_next_actions(self) -> "Dataset":
        """This dataset with `next_actions` (derived by `next_actions_of` unless present). Only agents
        that use them pay for the derivation and for carrying them in every batch."""
        if "next_actions" in self.arrays:
            return self
        return dataclasses.replace(self, arrays={**self.arrays, "next_actions": next_actions_of(self.arrays)})

    def __len__(self) -> int:
        return len(self.arrays["observations"])

    @property
    def observation_shape(self) -> tuple[int, ...]:
        """The shape of one (stacked) observation as the agent sees it."""
        shape = self.arrays["observations"].shape[1:]
        return (*shape[:-1], shape[-1] * self.frame_stack)

    @property
    def observation_dim(self) -> int:
        return int(self.observation_shape[-1])

    @property
    def action_dim(self) -> int:
        return int(self.arrays["actions"].shape[-1])

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        idx = rng.integers(0, len(self), size=batch_size)
        return gather_transitions(self.arrays, idx, self.frame_stack)
