"""BC: Gaussian behaviour cloning, the floor every offline RL agent should clear.

The actor is N(tanh(f(s)), diag(sigma^2)) with a learned state-independent sigma, trained by maximum
likelihood on the data's actions; it acts with the mean, as FQL's BC baseline evaluates. A unimodal
Gaussian averages the data's modes: on multimodal data it follows the majority, never the reward.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import flax
import jax
import jax.numpy as jnp
from flax.training.train_state import TrainState

from codrift.agents.common import (example_inputs, gaussian_log_prob, gradient_step, make_train_state,
                                   raise_for_problems, shared_config_problems)
from codrift.networks import GaussianActor

Batch = dict[str, jax.Array]


@dataclasses.dataclass(frozen=True)
class BCConfig:
    """FQL's protocol (Adam 3e-4, batch 256, 4x512 GELU MLP, no layer norm in the actor)."""

    actor_hidden_dims: tuple[int, ...] = (512, 512, 512, 512)
    actor_layer_norm: bool = False
    learning_rate: float = 3e-4
    batch_size: int = 256
    encoder: str | None = None

    def __post_init__(self) -> None:
        raise_for_problems(self, shared_config_problems(self))


class BCAgent(flax.struct.PyTreeNode):
    config_class: ClassVar[type] = BCConfig

    rng: jax.Array
    actor: TrainState
    config: BCConfig = flax.struct.field(pytree_node=False)
    action_dim: int = flax.struct.field(pytree_node=False)
    observation_ndim: int = flax.struct.field(pytree_node=False, default=1)

    @classmethod
    def create(cls, seed: int, observation_shape: int | tuple[int, ...], action_dim: int,
               config: BCConfig) -> "BCAgent":
        rng, actor_key = jax.random.split(jax.random.PRNGKey(seed))
        example_obs, _ = example_inputs(observation_shape, action_dim)
        actor_net = GaussianActor(config.actor_hidden_dims, action_dim, config.actor_layer_norm, config.encoder)
        actor = make_train_state(actor_net, actor_key, example_obs, learning_rate=config.learning_rate)
        return cls(rng=rng, actor=actor, config=config, action_dim=action_dim, observation_ndim=example_obs.ndim - 1)

    def actor_loss(self, actor_params, batch: Batch) -> tuple[jax.Array, dict]:
        mean, log_std = self.actor.apply_fn({"params": actor_params}, batch["observations"])
        log_prob = gaussian_log_prob(mean, log_std, batch["actions"])
        loss = -log_prob.mean()
        mse = jnp.mean(jnp.sum(jnp.square(mean - batch["actions"]), -1))
        return loss, {"actor_loss": loss, "bc_mse": mse, "std": jnp.exp(log_std).mean()}

    @jax.jit
    def update(self, batch: Batch) -> tuple["BCAgent", dict]:
        actor, info = gradient_step(self.actor, self.actor_loss, batch)
        return self.replace(actor=actor), info

    @jax.jit
    def validation_metrics(self, batch: Batch, rng: jax.Array) -> dict:
        return self.actor_loss(self.actor.params, batch)[1]

    @jax.jit
    def sample_actions(self, observations: jax.Array, rng: jax.Array) -> jax.Array:
        """The Gaussian's mean (deterministic evaluation); `observations` (..., *obs_shape)."""
        return self.actor.apply_fn({"params": self.actor.params}, observations)[0]
