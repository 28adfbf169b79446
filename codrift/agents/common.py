"""Pieces every agent shares, so that no agent file re-implements them: optimizer state,
Q aggregation, Polyak target updates and the TD target."""

from __future__ import annotations

from typing import Any, Literal

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax.training.train_state import TrainState


def example_inputs(observation_shape: int | tuple[int, ...], action_dim: int) -> tuple[jax.Array, jax.Array]:
    """A batch of one zero observation and action, for initialising parameters."""
    shape = (observation_shape,) if isinstance(observation_shape, int) else tuple(observation_shape)
    return jnp.zeros((1, *shape)), jnp.zeros((1, action_dim))


def make_train_state(module: nn.Module, key: jax.Array, *example_args: jax.Array,
                     learning_rate: float = 3e-4) -> TrainState:
    params = module.init(key, *example_args)["params"]
    return TrainState.create(apply_fn=module.apply, params=params, tx=optax.adam(learning_rate))


def aggregate_q(q: jax.Array, how: Literal["mean", "min"]) -> jax.Array:
    """Combine an ensemble's (num_critics, ...) values: FQL's `q_agg` (mean, or min as in clipped double Q)."""
    return q.mean(0) if how == "mean" else q.min(0)


def polyak_update(params: Any, target_params: Any, rate: float) -> Any:
    return jax.tree_util.tree_map(lambda p, t: rate * p + (1.0 - rate) * t, params, target_params)


def td_target(rewards: jax.Array, masks: jax.Array, next_value: jax.Array, discount: float) -> jax.Array:
    """r + gamma * mask * V(s'); `mask` is 0 only where the episode terminated (not at a time limit)."""
    return rewards + discount * masks * next_value
