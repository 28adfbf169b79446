"""FQL: flow Q-learning (Park, Li and Levine 2025).

A behaviour flow v(s, a_t, t) learns the data's action distribution by flow matching; a one-step
policy mu(s, z) is distilled from it (alpha * ||mu(s, z) - flow(s, z)||^2, the flow integrated from
the same noise z by 10 Euler steps) while maximising Q(s, mu(s, z)). Critics learn by TD with
a' = mu(s', z'). It acts with one noise draw through mu, as FQL does.

`alpha` is FQL's per-task value from the task table (cube/scene 300, puzzle 1000, antmaze 10,
humanoidmaze 30, antsoccer 10). Ours: the one-step policy is the shared tanh generator
(`GeneratorPolicy`), where FQL's is an unsquashed MLP whose output is clipped.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, Literal

import flax
import jax
import jax.numpy as jnp
from flax.training.train_state import TrainState

from codrift.agents.common import (aggregate_q, euler_flow_actions, example_inputs, flow_matching_loss,
                                   gradient_step, make_critic, make_flow, make_train_state, polyak_update,
                                   raise_for_problems, shared_config_problems, td_target)
from codrift.networks import GeneratorPolicy

Batch = dict[str, jax.Array]


@dataclasses.dataclass(frozen=True)
class FQLConfig:
    actor_hidden_dims: tuple[int, ...] = (512, 512, 512, 512)  # both the flow and the one-step policy
    critic_hidden_dims: tuple[int, ...] = (512, 512, 512, 512)
    actor_layer_norm: bool = False
    critic_layer_norm: bool = True
    learning_rate: float = 3e-4
    batch_size: int = 256
    discount: float = 0.99
    target_update_rate: float = 0.005
    q_agg: Literal["mean", "min"] = "mean"
    alpha: float = 300.0  # distillation weight (the task table's FQL alpha)
    flow_steps: int = 10
    normalize_q_loss: bool = False  # FQL's option: divide the Q term by the batch's mean |Q|
    encoder: str | None = None

    def __post_init__(self) -> None:
        problems = shared_config_problems(self)
        if self.alpha < 0:
            problems.append(f"alpha must be >= 0, got {self.alpha}")
        if self.flow_steps < 1:
            problems.append(f"flow_steps must be >= 1, got {self.flow_steps}")
        raise_for_problems(self, problems)


class FQLAgent(flax.struct.PyTreeNode):
    config_class: ClassVar[type] = FQLConfig

    rng: jax.Array
    flow: TrainState
    actor: TrainState  # the one-step policy
    critic: TrainState
    target_critic_params: Any
    config: FQLConfig = flax.struct.field(pytree_node=False)
    action_dim: int = flax.struct.field(pytree_node=False)
    observation_ndim: int = flax.struct.field(pytree_node=False, default=1)

    @staticmethod
    def alpha_from_fql(fql_alpha: float, action_dim: int) -> float:
        return fql_alpha

    @classmethod
    def create(cls, seed: int, observation_shape: int | tuple[int, ...], action_dim: int,
               config: FQLConfig) -> "FQLAgent":
        rng, flow_key, actor_key, critic_key = jax.random.split(jax.random.PRNGKey(seed), 4)
        example_obs, example_act = example_inputs(observation_shape, action_dim)
        flow = make_flow(config, flow_key, example_obs, example_act)
        actor = make_train_state(GeneratorPolicy(config.actor_hidden_dims, action_dim, config.actor_layer_norm,
                                                 config.encoder), actor_key, example_obs, example_act,
                                 learning_rate=config.learning_rate)
        critic = make_critic(config, critic_key, example_obs, example_act)
        return cls(rng=rng, flow=flow, actor=actor, critic=critic, target_critic_params=critic.params, config=config,
                   action_dim=action_dim, observation_ndim=example_obs.ndim - 1)

    def critic_loss(self, critic_params, batch: Batch, rng: jax.Array) -> tuple[jax.Array, dict]:
        noise = jax.random.normal(rng, batch["actions"].shape)
        next_actions = self.actor.apply_fn({"params": self.actor.params}, batch["next_observations"], noise)
        next_q = self.critic.apply_fn({"params": self.target_critic_params}, batch["next_observations"], next_actions)
        target = td_target(batch["rewards"], batch["masks"], aggregate_q(next_q, self.config.q_agg),
                           self.config.discount)
        q = self.critic.apply_fn({"params": critic_params}, batch["observations"], batch["actions"])
        loss = jnp.mean(jnp.square(q - jax.lax.stop_gradient(target)))
        return loss, {"critic_loss": loss, "q_mean": q.mean(), "q_max": q.max(), "q_min": q.min()}

    def flow_loss(self, flow_params, batch: Batch, rng: jax.Array) -> tuple[jax.Array, dict]:
        loss = flow_matching_loss(self.flow.apply_fn, flow_params, batch["observations"], batch["actions"], rng)
        return loss, {"flow_loss": loss}

    def actor_loss(self, actor_params, batch: Batch, rng: jax.Array) -> tuple[jax.Array, dict]:
        cfg = self.config
        observations = batch["observations"]
        noise = jax.random.normal(rng, batch["actions"].shape)
        flow_actions = jax.lax.stop_gradient(
            euler_flow_actions(self.flow.apply_fn, self.flow.params, observations, noise, cfg.flow_steps))
        actions = self.actor.apply_fn({"params": actor_params}, observations, noise)
        distill = jnp.mean(jnp.sum(jnp.square(actions - flow_actions), axis=-1))
        q = self.critic.apply_fn({"params": self.critic.params}, observations, actions).mean(0)
        q_loss = -q.mean()
        if cfg.normalize_q_loss:
            q_loss = q_loss * jax.lax.stop_gradient(1.0 / (jnp.abs(q).mean() + 1e-6))
        loss = cfg.alpha * distill + q_loss
        return loss, {"actor_loss": loss, "distill_loss": distill, "q_loss": q_loss,
                      "bc_mse": jnp.mean(jnp.sum(jnp.square(actions - batch["actions"]), -1))}

    @jax.jit
    def update(self, batch: Batch) -> tuple["FQLAgent", dict]:
        rng, critic_key, flow_key, actor_key = jax.random.split(self.rng, 4)
        critic, critic_info = gradient_step(self.critic, self.critic_loss, batch, critic_key)
        flow, flow_info = gradient_step(self.flow, self.flow_loss, batch, flow_key)
        actor, actor_info = gradient_step(self.actor, self.actor_loss, batch, actor_key)
        target = polyak_update(critic.params, self.target_critic_params, self.config.target_update_rate)
        agent = self.replace(rng=rng, flow=flow, actor=actor, critic=critic, target_critic_params=target)
        return agent, {**critic_info, **flow_info, **actor_info}

    @jax.jit
    def validation_metrics(self, batch: Batch, rng: jax.Array) -> dict:
        critic_key, flow_key, actor_key = jax.random.split(rng, 3)
        return {**self.critic_loss(self.critic.params, batch, critic_key)[1],
                **self.flow_loss(self.flow.params, batch, flow_key)[1],
                **self.actor_loss(self.actor.params, batch, actor_key)[1]}

    @jax.jit
    def sample_actions(self, observations: jax.Array, rng: jax.Array) -> jax.Array:
        """One noise draw through the one-step policy; `observations` (..., *obs_shape)."""
        batch_shape = observations.shape[: observations.ndim - self.observation_ndim]
        noise = jax.random.normal(rng, batch_shape + (self.action_dim,))
        return jnp.clip(self.actor.apply_fn({"params": self.actor.params}, observations, noise), -1.0, 1.0)
