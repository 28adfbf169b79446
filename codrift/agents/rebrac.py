"""ReBRAC: TD3+BC with behaviour penalties in both the actor and the critic (Tarasov et al. 2023).

A deterministic actor a = tanh(f(s)) maximises Q(s, a) / mean|Q| - alpha_actor * ||a - a_data||^2;
the critic's target is r + gamma * mask * (Q'(s', a') - alpha_critic * ||a' - a'_data||^2), with
a' = clip(pi'(s') + clip(N(0, sigma^2), -c, c)) from the target actor (TD3's target smoothing) and
a'_data the data's next action. Critics carry layer norm; the actor is updated every
`policy_delay` steps, target networks then move by Polyak averaging.

Values that are ours: alpha_actor = 1.0 and alpha_critic = 0.01 (points of the grid FQL's ReBRAC
baseline was tuned over, not per-task tuned values); TD3's sigma = 0.2, c = 0.5 and policy delay 2;
ReBRAC's Q normalisation by the batch's mean |Q|. Batch 256 (FQL's), not ReBRAC's 1024. `q_agg`
comes from the task table (ReBRAC used the min). No `alpha_from_fql`: FQL's alpha weighs a
distillation loss against an unnormalised Q and has no fixed relation to these penalties.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, Literal

import flax
import jax
import jax.numpy as jnp
from flax.training.train_state import TrainState

from codrift.agents.common import (aggregate_q, example_inputs, gradient_step, make_critic, make_train_state,
                                   polyak_update, raise_for_problems, shared_config_problems, td_target)
from codrift.networks import DeterministicActor

Batch = dict[str, jax.Array]


@dataclasses.dataclass(frozen=True)
class ReBRACConfig:
    actor_hidden_dims: tuple[int, ...] = (512, 512, 512, 512)
    critic_hidden_dims: tuple[int, ...] = (512, 512, 512, 512)
    actor_layer_norm: bool = False
    critic_layer_norm: bool = True
    learning_rate: float = 3e-4
    batch_size: int = 256
    discount: float = 0.99
    target_update_rate: float = 0.005
    q_agg: Literal["mean", "min"] = "mean"
    alpha_actor: float = 1.0
    alpha_critic: float = 0.01
    target_noise: float = 0.2
    target_noise_clip: float = 0.5
    policy_delay: int = 2
    encoder: str | None = None

    def __post_init__(self) -> None:
        problems = shared_config_problems(self)
        if self.alpha_actor < 0 or self.alpha_critic < 0:
            problems.append(f"alpha_actor and alpha_critic must be >= 0, got {self.alpha_actor}, {self.alpha_critic}")
        if self.policy_delay < 1:
            problems.append(f"policy_delay must be >= 1, got {self.policy_delay}")
        raise_for_problems(self, problems)


class ReBRACAgent(flax.struct.PyTreeNode):
    config_class: ClassVar[type] = ReBRACConfig
    needs_next_actions: ClassVar[bool] = True  # the critic penalty compares with the data's action at s'

    rng: jax.Array
    step: jax.Array
    actor: TrainState
    critic: TrainState
    target_actor_params: Any
    target_critic_params: Any
    config: ReBRACConfig = flax.struct.field(pytree_node=False)
    action_dim: int = flax.struct.field(pytree_node=False)
    observation_ndim: int = flax.struct.field(pytree_node=False, default=1)

    @classmethod
    def create(cls, seed: int, observation_shape: int | tuple[int, ...], action_dim: int,
               config: ReBRACConfig) -> "ReBRACAgent":
        rng, actor_key, critic_key = jax.random.split(jax.random.PRNGKey(seed), 3)
        example_obs, example_act = example_inputs(observation_shape, action_dim)
        actor = make_train_state(DeterministicActor(config.actor_hidden_dims, action_dim, config.actor_layer_norm,
                                                    config.encoder), actor_key, example_obs,
                                 learning_rate=config.learning_rate)
        critic = make_critic(config, critic_key, example_obs, example_act)
        return cls(rng=rng, step=jnp.zeros((), jnp.int32), actor=actor, critic=critic,
                   target_actor_params=actor.params, target_critic_params=critic.params, config=config,
                   action_dim=action_dim, observation_ndim=example_obs.ndim - 1)

    def critic_loss(self, critic_params, batch: Batch, rng: jax.Array) -> tuple[jax.Array, dict]:
        cfg = self.config
        next_actions = self.actor.apply_fn({"params": self.target_actor_params}, batch["next_observations"])
        noise = jnp.clip(cfg.target_noise * jax.random.normal(rng, next_actions.shape),
                         -cfg.target_noise_clip, cfg.target_noise_clip)
        next_actions = jnp.clip(next_actions + noise, -1.0, 1.0)
        next_q = aggregate_q(self.critic.apply_fn({"params": self.target_critic_params}, batch["next_observations"],
                                                  next_actions), cfg.q_agg)
        penalty = jnp.sum(jnp.square(next_actions - batch["next_actions"]), axis=-1)
        target = td_target(batch["rewards"], batch["masks"], next_q - cfg.alpha_critic * penalty, cfg.discount)
        q = self.critic.apply_fn({"params": critic_params}, batch["observations"], batch["actions"])
        loss = jnp.mean(jnp.square(q - jax.lax.stop_gradient(target)))
        return loss, {"critic_loss": loss, "q_mean": q.mean(), "q_max": q.max(), "q_min": q.min(),
                      "critic_penalty": penalty.mean()}

    def actor_loss(self, actor_params, batch: Batch) -> tuple[jax.Array, dict]:
        actions = self.actor.apply_fn({"params": actor_params}, batch["observations"])
        q = self.critic.apply_fn({"params": self.critic.params}, batch["observations"], actions).mean(0)
        scale = jax.lax.stop_gradient(1.0 / (jnp.abs(q).mean() + 1e-6))
        bc_mse = jnp.mean(jnp.sum(jnp.square(actions - batch["actions"]), axis=-1))
        loss = -scale * q.mean() + self.config.alpha_actor * bc_mse
        return loss, {"actor_loss": loss, "bc_mse": bc_mse, "actor_q": q.mean()}

    @jax.jit
    def update(self, batch: Batch) -> tuple["ReBRACAgent", dict]:
        cfg = self.config
        rng, critic_key = jax.random.split(self.rng)
        critic, critic_info = gradient_step(self.critic, self.critic_loss, batch, critic_key)
        stepped_actor, actor_info = gradient_step(self.actor, self.actor_loss, batch)
        # TD3's delay: the actor and both targets move only on every `policy_delay`-th step.
        delayed = (self.step % cfg.policy_delay) == 0
        keep = lambda new, old: jax.tree_util.tree_map(lambda n, o: jnp.where(delayed, n, o), new, old)  # noqa: E731
        actor = keep(stepped_actor, self.actor)
        target_actor = keep(polyak_update(actor.params, self.target_actor_params, cfg.target_update_rate),
                            self.target_actor_params)
        target_critic = keep(polyak_update(critic.params, self.target_critic_params, cfg.target_update_rate),
                             self.target_critic_params)
        agent = self.replace(rng=rng, step=self.step + 1, actor=actor, critic=critic,
                             target_actor_params=target_actor, target_critic_params=target_critic)
        return agent, {**critic_info, **actor_info}

    @jax.jit
    def validation_metrics(self, batch: Batch, rng: jax.Array) -> dict:
        return {**self.critic_loss(self.critic.params, batch, rng)[1], **self.actor_loss(self.actor.params, batch)[1]}

    @jax.jit
    def sample_actions(self, observations: jax.Array, rng: jax.Array) -> jax.Array:
        """The deterministic actor's action; `observations` (..., *obs_shape)."""
        return self.actor.apply_fn({"params": self.actor.params}, observations)
