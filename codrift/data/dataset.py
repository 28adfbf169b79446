"""Transition datasets held as flat arrays, checked once, sampled uniformly."""

from __future__ import annotations

import dataclasses

import numpy as np


@dataclasses.dataclass(frozen=True)
class Dataset:
    """Arrays with one row per transition: observations, actions, rewards, masks, next_observations."""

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
        return cls({k: np.asarray(arrays[k]) for k in cls.KEYS})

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
