"""IFQL: a flow behaviour policy with an IQL value, acting by best-of-N (FQL paper's flow IDQL variant).

The flow v(s, a_t, t) learns the data's actions by flow matching, independently of the value;
V and Q are learned as in IQL (expectile 0.9, `codrift/agents/common.py`). To act it draws
`num_candidates` = 32 actions from the flow (10 Euler steps) and takes the one with the highest Q.

Ours: `q_agg` (the task table's) aggregates the two critics both for V's target and for ranking
candidates. No `alpha_from_fql`: IFQL has no behaviour-regularisation weight; N plays that role.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, Literal

import flax
import jax
import jax.numpy as jnp
from flax.training.train_state import TrainState

from codrift.agents.common import (aggregate_q, euler_flow_actions, example_inputs, flow_matching_loss,
                                   gradient_step, implicit_critic_loss, implicit_value_loss, make_critic,
                                   make_flow, make_value, polyak_update, raise_for_problems,
                                   shared_config_problems)

Batch = dict[str, jax.Array]


@dataclasses.dataclass(frozen=True)
class IFQLConfig:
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
    flow_steps: int = 10
    num_candidates: int = 32
    encoder: str | None = None

    def __post_init__(self) -> None:
        problems = shared_config_problems(self)
        if self.flow_steps < 1 or self.num_candidates < 1:
            problems.append(f"flow_steps and num_candidates must be >= 1, got {self.flow_steps}, {self.num_candidates}")
        raise_for_problems(self, problems)


class IFQLAgent(flax.struct.PyTreeNode):
    config_class: ClassVar[type] = IFQLConfig

    rng: jax.Array
    flow: TrainState
    critic: TrainState
    value: TrainState
    target_critic_params: Any
    config: IFQLConfig = flax.struct.field(pytree_node=False)
    action_dim: int = flax.struct.field(pytree_node=False)
    observation_ndim: int = flax.struct.field(pytree_node=False, default=1)

    @classmethod
    def create(cls, seed: int, observation_shape: int | tuple[int, ...], action_dim: int,
               config: IFQLConfig) -> "IFQLAgent":
        rng, flow_key, critic_key, value_key = jax.random.split(jax.random.PRNGKey(seed), 4)
        example_obs, example_act = example_inputs(observation_shape, action_dim)
        flow = make_flow(config, flow_key, example_obs, example_act)
        critic = make_critic(config, critic_key, example_obs, example_act)
        value = make_value(config, value_key, example_obs)
        return cls(rng=rng, flow=flow, critic=critic, value=value, target_critic_params=critic.params, config=config,
                   action_dim=action_dim, observation_ndim=example_obs.ndim - 1)

    def value_loss(self, value_params, batch: Batch) -> tuple[jax.Array, dict]:
        return implicit_value_loss(self.value.apply_fn, value_params, self.critic.apply_fn, self.target_critic_params,
                                   batch, self.config.expectile, self.config.q_agg)

    def critic_loss(self, critic_params, batch: Batch) -> tuple[jax.Array, dict]:
        return implicit_critic_loss(self.critic.apply_fn, critic_params, self.value.apply_fn, self.value.params,
                                    batch, self.config.discount)

    def flow_loss(self, flow_params, batch: Batch, rng: jax.Array) -> tuple[jax.Array, dict]:
        loss = flow_matching_loss(self.flow.apply_fn, flow_params, batch["observations"], batch["actions"], rng)
        return loss, {"flow_loss": loss}

    @jax.jit
    def update(self, batch: Batch) -> tuple["IFQLAgent", dict]:
        rng, flow_key = jax.random.split(self.rng)
        value, value_info = gradient_step(self.value, self.value_loss, batch)
        critic, critic_info = gradient_step(self.critic, self.critic_loss, batch)
        flow, flow_info = gradient_step(self.flow, self.flow_loss, batch, flow_key)
        target = polyak_update(critic.params, self.target_critic_params, self.config.target_update_rate)
        agent = self.replace(rng=rng, flow=flow, critic=critic, value=value, target_critic_params=target)
        return agent, {**value_info, **critic_info, **flow_info}

    @jax.jit
    def validation_metrics(self, batch: Batch, rng: jax.Array) -> dict:
        return {**self.value_loss(self.value.params, batch)[1], **self.critic_loss(self.critic.params, batch)[1],
                **self.flow_loss(self.flow.params, batch, rng)[1]}

    @jax.jit
    def sample_actions(self, observations: jax.Array, rng: jax.Array) -> jax.Array:
        """The best of `num_candidates` flow samples by Q; `observations` (..., *obs_shape)."""
        cfg = self.config
        batch_shape = observations.shape[: observations.ndim - self.observation_ndim]
        noise = jax.random.normal(rng, batch_shape + (cfg.num_candidates, self.action_dim))
        candidates = euler_flow_actions(self.flow.apply_fn, self.flow.params, observations, noise, cfg.flow_steps)
        q = aggregate_q(self.critic.apply_fn({"params": self.critic.params}, observations, candidates), cfg.q_agg)
        best = jnp.argmax(q, axis=-1)
        return jnp.take_along_axis(candidates, best[..., None, None], axis=-2)[..., 0, :]
