"""Transition datasets held as flat arrays, checked once, sampled uniformly."""

from __future__ import annotations

import dataclasses

import numpy as np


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
    """Arrays with one row per transition: observations, actions, rewards, masks, next_observations,
    and next_actions (derived by `next_actions_of` when not given)."""

    KEYS = ("observations", "actions", "rewards", "masks", "next_observations")

    arrays: dict[str, np.ndarray]

    @classmethod
    def from_arrays(cls, arrays: dict[str, np.ndarray], source: str = "dataset") -> "Dataset":
        missing = [k for k in cls.KEYS if k not in arrays]
        if missing:
            raise ValueError(f"{source}: missing {missing}; a transition dataset needs {list(cls.KEYS)}")
        n = len(arrays["observations"])
        for key in cls.KEYS:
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
        kept = {k: np.asarray(arrays[k]) for k in cls.KEYS}
        kept["next_actions"] = np.asarray(arrays["next_actions"]) if "next_actions" in arrays else next_actions_of(kept)
        if kept["next_actions"].shape != kept["actions"].shape:
            raise ValueError(f"{source}: next_actions and actions differ in shape")
        return cls(kept)

    def __len__(self) -> int:
        return len(self.arrays["observations"])

    @property
    def observation_dim(self) -> int:
        return int(self.arrays["observations"].shape[-1])

    @property
    def action_dim(self) -> int:
        return int(self.arrays["actions"].shape[-1])

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        idx = rng.integers(0, len(self), size=batch_size)
        return {k: v[idx] for k, v in self.arrays.items()}
