"""IQL: expectile value learning with an advantage-weighted (AWR) Gaussian actor (Kostrikov et al. 2022).

V(s) fits the 0.9-expectile of the target critic's Q(s, a) over data actions, Q fits r + gamma V(s'),
and the actor maximises exp(beta (Q(s, a) - V(s))) * log pi(a | s) on data actions only, so no
action outside the data is ever evaluated. It acts with the Gaussian's mean.

Values that are ours: beta = awr_temperature = 10 (IQL's AntMaze setting; FQL tunes it per task),
exponentiated advantages clipped at 100 (IQL's reference clip), the value net the critics' size with
layer norm. `q_agg` (the task table's) aggregates the two target critics for V; IQL used the min.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, Literal

import flax
import jax
import jax.numpy as jnp
from flax.training.train_state import TrainState

from codrift.agents.common import (aggregate_q, example_inputs, gaussian_log_prob, gradient_step,
                                   implicit_critic_loss, implicit_value_loss, make_critic, make_train_state,
                                   make_value, polyak_update, raise_for_problems, shared_config_problems)
from codrift.networks import GaussianActor

Batch = dict[str, jax.Array]


@dataclasses.dataclass(frozen=True)
class IQLConfig:
    actor_hidden_dims: tuple[int, ...] = (512, 512, 512, 512)
    critic_hidden_dims: tuple[int, ...] = (512, 512, 512, 512)  # also the value network's
    actor_layer_norm: bool = False
    critic_layer_norm: bool = True
    learning_rate: float = 3e-4
    batch_size: int = 256
    discount: float = 0.99
    target_update_rate: float = 0.005
    q_agg: Literal["mean", "min"] = "mean"
    expectile: float = 0.9
    awr_temperature: float = 10.0  # beta, the inverse temperature of the advantage weights
    max_weight: float = 100.0
    encoder: str | None = None

    def __post_init__(self) -> None:
        problems = shared_config_problems(self)
        if self.awr_temperature < 0:
            problems.append(f"awr_temperature must be >= 0, got {self.awr_temperature}")
        raise_for_problems(self, problems)


class IQLAgent(flax.struct.PyTreeNode):
    config_class: ClassVar[type] = IQLConfig

    rng: jax.Array
    actor: TrainState
    critic: TrainState
    value: TrainState
    target_critic_params: Any
    config: IQLConfig = flax.struct.field(pytree_node=False)
    action_dim: int = flax.struct.field(pytree_node=False)
    observation_ndim: int = flax.struct.field(pytree_node=False, default=1)

    @classmethod
    def create(cls, seed: int, observation_shape: int | tuple[int, ...], action_dim: int,
               config: IQLConfig) -> "IQLAgent":
        rng, actor_key, critic_key, value_key = jax.random.split(jax.random.PRNGKey(seed), 4)
        example_obs, example_act = example_inputs(observation_shape, action_dim)
        actor = make_train_state(GaussianActor(config.actor_hidden_dims, action_dim, config.actor_layer_norm,
                                               config.encoder), actor_key, example_obs,
                                 learning_rate=config.learning_rate)
        critic = make_critic(config, critic_key, example_obs, example_act)
        value = make_value(config, value_key, example_obs)
        return cls(rng=rng, actor=actor, critic=critic, value=value, target_critic_params=critic.params,
                   config=config, action_dim=action_dim, observation_ndim=example_obs.ndim - 1)

    def value_loss(self, value_params, batch: Batch) -> tuple[jax.Array, dict]:
        return implicit_value_loss(self.value.apply_fn, value_params, self.critic.apply_fn, self.target_critic_params,
                                   batch, self.config.expectile, self.config.q_agg)

    def critic_loss(self, critic_params, batch: Batch) -> tuple[jax.Array, dict]:
        return implicit_critic_loss(self.critic.apply_fn, critic_params, self.value.apply_fn, self.value.params,
                                    batch, self.config.discount)

    def actor_loss(self, actor_params, batch: Batch) -> tuple[jax.Array, dict]:
        cfg = self.config
        q = aggregate_q(self.critic.apply_fn({"params": self.target_critic_params}, batch["observations"],
                                             batch["actions"]), cfg.q_agg)
        advantage = q - self.value.apply_fn({"params": self.value.params}, batch["observations"])
        weights = jax.lax.stop_gradient(jnp.minimum(jnp.exp(cfg.awr_temperature * advantage), cfg.max_weight))
        mean, log_std = self.actor.apply_fn({"params": actor_params}, batch["observations"])
        loss = -jnp.mean(weights * gaussian_log_prob(mean, log_std, batch["actions"]))
        return loss, {"actor_loss": loss, "advantage_mean": advantage.mean(), "awr_weight_mean": weights.mean(),
                      "bc_mse": jnp.mean(jnp.sum(jnp.square(mean - batch["actions"]), -1))}

    @jax.jit
    def update(self, batch: Batch) -> tuple["IQLAgent", dict]:
        value, value_info = gradient_step(self.value, self.value_loss, batch)
        critic, critic_info = gradient_step(self.critic, self.critic_loss, batch)
        actor, actor_info = gradient_step(self.actor, self.actor_loss, batch)
        target = polyak_update(critic.params, self.target_critic_params, self.config.target_update_rate)
        agent = self.replace(actor=actor, critic=critic, value=value, target_critic_params=target)
        return agent, {**value_info, **critic_info, **actor_info}

    @jax.jit
    def validation_metrics(self, batch: Batch, rng: jax.Array) -> dict:
        return {**self.value_loss(self.value.params, batch)[1], **self.critic_loss(self.critic.params, batch)[1],
                **self.actor_loss(self.actor.params, batch)[1]}

    @jax.jit
    def sample_actions(self, observations: jax.Array, rng: jax.Array) -> jax.Array:
        """The Gaussian's mean (deterministic evaluation); `observations` (..., *obs_shape)."""
        return self.actor.apply_fn({"params": self.actor.params}, observations)[0]
