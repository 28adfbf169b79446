"""CoDrift: a one-step generator policy trained by compositional drifting plus a value field.

The policy is a = tanh(f(s, eps)), eps ~ N(0, I). Each update draws K actions per state,
moves them along V = alpha*lam*V_cond + alpha*(1-lam)*V_marg + grad_a Q (see
`codrift/fields.py`) and regresses the generator onto the stop-gradient targets a + V.
Two critics learn by TD with target a' ~ pi(s') and Polyak-averaged target networks.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar, Literal

import flax
import jax
import jax.numpy as jnp
from flax.training.train_state import TrainState

from codrift.agents.common import aggregate_q, example_inputs, make_train_state, polyak_update, td_target
from codrift.fields import codrift_field, conditional_field, marginal_field
from codrift.networks import CriticEnsemble, GeneratorPolicy

Batch = dict[str, jax.Array]


@dataclasses.dataclass(frozen=True)
class CoDriftConfig:
    """Hyperparameters of one CoDrift agent. Defaults are the paper-size setting (FQL's networks
    and optimizer) with K, tau and lambda chosen by the measurements in the README."""

    actor_hidden_dims: tuple[int, ...] = (512, 512, 512, 512)
    critic_hidden_dims: tuple[int, ...] = (512, 512, 512, 512)
    actor_layer_norm: bool = False
    critic_layer_norm: bool = True
    learning_rate: float = 3e-4
    batch_size: int = 256
    discount: float = 0.99
    target_update_rate: float = 0.005
    q_agg: Literal["mean", "min"] = "mean"
    num_samples: int = 16  # K generated actions per state in the actor update
    temperature: float = 0.1  # tau of the Laplace kernel, on raw L2 distance in action space
    alpha: float = 120.0  # drift weight; 2 * alpha_FQL / action_dim (cube: 2 * 300 / 5)
    lam: float = 0.5  # conditional share of the drift; 1 = no marginal field, 0 = no conditional
    repulsion: bool = True  # False drops both repulsive terms (ablation)
    normalize_value: bool = False  # divide grad Q by the batch's mean |Q| (FQL's normalize_q_loss)
    encoder: str | None = None  # pixel tasks: "impala_small" (codrift/encoders.py), one per network

    def __post_init__(self) -> None:
        problems = []
        if self.q_agg not in ("mean", "min"):
            problems.append(f"q_agg must be 'mean' or 'min', got {self.q_agg!r}")
        if not 0.0 <= self.lam <= 1.0:
            problems.append(f"lam must lie in [0, 1], got {self.lam}")
        if self.temperature <= 0:
            problems.append(f"temperature must be > 0, got {self.temperature}")
        if self.num_samples < 1 or self.batch_size < 1:
            problems.append("num_samples and batch_size must be >= 1")
        if self.alpha < 0:
            problems.append(f"alpha must be >= 0, got {self.alpha}")
        if problems:
            raise ValueError("invalid CoDriftConfig: " + "; ".join(problems))


class CoDriftAgent(flax.struct.PyTreeNode):
    config_class: ClassVar[type] = CoDriftConfig

    rng: jax.Array
    actor: TrainState
    critic: TrainState
    target_critic_params: Any
    config: CoDriftConfig = flax.struct.field(pytree_node=False)
    action_dim: int = flax.struct.field(pytree_node=False)
    observation_ndim: int = flax.struct.field(pytree_node=False, default=1)  # 3 for images (H, W, C)

    @staticmethod
    def alpha_from_fql(fql_alpha: float, action_dim: int) -> float:
        """CoDrift's drift weight for a task where FQL uses `fql_alpha`: the same behaviour-to-value
        balance on a particle's gradient (README, "The method and the defaults"); our conversion."""
        return 2.0 * fql_alpha / action_dim

    @classmethod
    def create(cls, seed: int, observation_shape: int | tuple[int, ...], action_dim: int,
               config: CoDriftConfig) -> "CoDriftAgent":
        rng, actor_key, critic_key = jax.random.split(jax.random.PRNGKey(seed), 3)
        example_obs, example_act = example_inputs(observation_shape, action_dim)
        actor_net = GeneratorPolicy(config.actor_hidden_dims, action_dim, config.actor_layer_norm, config.encoder)
        critic_net = CriticEnsemble(config.critic_hidden_dims, num_critics=2, layer_norm=config.critic_layer_norm,
                                    encoder=config.encoder)
        actor = make_train_state(actor_net, actor_key, example_obs, example_act, learning_rate=config.learning_rate)
        critic = make_train_state(critic_net, critic_key, example_obs, example_act, learning_rate=config.learning_rate)
        return cls(rng=rng, actor=actor, critic=critic, target_critic_params=critic.params, config=config,
                   action_dim=action_dim, observation_ndim=example_obs.ndim - 1)

    def _act(self, actor_params, observations: jax.Array, noise: jax.Array) -> jax.Array:
        return self.actor.apply_fn({"params": actor_params}, observations, noise)

    def _q(self, critic_params, observations: jax.Array, actions: jax.Array) -> jax.Array:
        return self.critic.apply_fn({"params": critic_params}, observations, actions)

    def critic_loss(self, critic_params, batch: Batch, rng: jax.Array) -> tuple[jax.Array, dict]:
        noise = jax.random.normal(rng, batch["actions"].shape)
        next_actions = jax.lax.stop_gradient(self._act(self.actor.params, batch["next_observations"], noise))
        next_q = self._q(self.target_critic_params, batch["next_observations"], next_actions)
        target = td_target(batch["rewards"], batch["masks"], aggregate_q(next_q, self.config.q_agg), self.config.discount)
        q = self._q(critic_params, batch["observations"], batch["actions"])
        loss = jnp.mean(jnp.square(q - target))
        return loss, {"critic_loss": loss, "q_mean": q.mean(), "q_max": q.max(), "q_min": q.min()}

    def actor_loss(self, actor_params, batch: Batch, rng: jax.Array) -> tuple[jax.Array, dict]:
        cfg = self.config
        batch_size = batch["observations"].shape[0]
        noise = jax.random.normal(rng, (batch_size, cfg.num_samples, self.action_dim))
        observations = batch["observations"]  # (B, ...); the networks share each state's features over K
        generated = self._act(actor_params, observations, noise)
        particles = jax.lax.stop_gradient(generated)

        def mean_q(actions):
            q = self._q(self.critic.params, observations, actions).mean(0)
            return q.sum(), q

        value_grad, q = jax.grad(mean_q, has_aux=True)(particles)
        if cfg.normalize_value:
            value_grad = value_grad / (jnp.abs(q).mean() + 1e-6)
        data_actions = batch["actions"]
        field = codrift_field(particles, data_actions, value_grad, cfg.alpha, cfg.lam, cfg.temperature, cfg.repulsion)
        target = jax.lax.stop_gradient(particles + field)
        loss = jnp.mean(jnp.sum(jnp.square(generated - target), axis=-1))

        norm = lambda v: jnp.linalg.norm(v, axis=-1).mean()  # noqa: E731
        info = {
            "actor_loss": loss,
            "field_norm": norm(field),
            "value_grad_norm": norm(value_grad),
            "particle_spread": jnp.std(particles, axis=1).mean(),
            "bc_mse": jnp.mean(jnp.sum(jnp.square(particles - data_actions[:, None]), -1)),
        }
        if cfg.lam > 0:
            info["conditional_norm"] = norm(conditional_field(particles, data_actions, cfg.temperature, cfg.repulsion))
        if cfg.lam < 1:
            info["marginal_norm"] = norm(marginal_field(particles, data_actions, cfg.temperature, cfg.repulsion))
        return loss, info

    @jax.jit
    def update(self, batch: Batch) -> tuple["CoDriftAgent", dict]:
        rng, critic_key, actor_key = jax.random.split(self.rng, 3)
        critic_grads, critic_info = jax.grad(self.critic_loss, has_aux=True)(self.critic.params, batch, critic_key)
        actor_grads, actor_info = jax.grad(self.actor_loss, has_aux=True)(self.actor.params, batch, actor_key)
        critic = self.critic.apply_gradients(grads=critic_grads)
        actor = self.actor.apply_gradients(grads=actor_grads)
        target = polyak_update(critic.params, self.target_critic_params, self.config.target_update_rate)
        agent = self.replace(rng=rng, actor=actor, critic=critic, target_critic_params=target)
        return agent, {**critic_info, **actor_info}

    @jax.jit
    def validation_metrics(self, batch: Batch, rng: jax.Array) -> dict:
        critic_key, actor_key = jax.random.split(rng)
        _, critic_info = self.critic_loss(self.critic.params, batch, critic_key)
        _, actor_info = self.actor_loss(self.actor.params, batch, actor_key)
        return {**critic_info, **actor_info}

    @jax.jit
    def sample_actions(self, observations: jax.Array, rng: jax.Array) -> jax.Array:
        """One noise draw and one forward pass; `observations` (..., *obs_shape) -> (..., action_dim)."""
        batch_shape = observations.shape[: observations.ndim - self.observation_ndim]
        noise = jax.random.normal(rng, batch_shape + (self.action_dim,))
        return jnp.clip(self._act(self.actor.params, observations, noise), -1.0, 1.0)
