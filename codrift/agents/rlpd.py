"""RLPD (Ball et al., 2023, "Efficient Online RL with Offline Data"): the online baseline.

SAC with a layer-normed ensemble of critics whose TD target is the minimum over a random subset
of target critics (REDQ-style), a high update-to-data ratio, entropy auto-tuning, and batches
drawn half from the offline data and half from the online data. No offline pre-training: the
offline data only enters through the replay buffer, so RLPD runs with 0 offline steps.

Each `update` receives `utd_ratio * batch_size` rows: the critics take `utd_ratio` consecutive
minibatch steps on them, then the actor and the temperature take one step on the last minibatch
(RLPD's schedule). Defaults are RLPD's published settings (10 critics, 2 for the target, UTD 20,
2x256 networks, Adam 3e-4, initial temperature 1, target entropy -action_dim / 2); the hidden
activation is GELU, the one this package's MLP uses, where RLPD uses ReLU.
"""

from __future__ import annotations

import dataclasses
from typing import Any, ClassVar

import flax
import flax.linen as nn
import jax
import jax.numpy as jnp
from flax.training.train_state import TrainState

from codrift.agents.common import example_inputs, make_train_state, polyak_update, td_target
from codrift.networks import CriticEnsemble, TanhGaussianPolicy, tanh_gaussian_sample

Batch = dict[str, jax.Array]


@dataclasses.dataclass(frozen=True)
class RLPDConfig:
    actor_hidden_dims: tuple[int, ...] = (256, 256)
    critic_hidden_dims: tuple[int, ...] = (256, 256)
    critic_layer_norm: bool = True
    num_critics: int = 10
    num_min_critics: int = 2  # size of the random subset whose minimum is the TD target
    learning_rate: float = 3e-4
    batch_size: int = 256  # rows per minibatch; half offline, half online with balanced sampling
    utd_ratio: int = 20  # critic updates per environment step
    discount: float = 0.99
    target_update_rate: float = 0.005
    init_temperature: float = 1.0
    target_entropy: float | None = None  # None: -action_dim / 2
    backup_entropy: bool = True  # subtract alpha * log pi(a'|s') in the TD target (soft Q)
    encoder: str | None = None

    def __post_init__(self) -> None:
        problems = []
        if not 1 <= self.num_min_critics <= self.num_critics:
            problems.append(f"num_min_critics must lie in [1, num_critics={self.num_critics}], "
                            f"got {self.num_min_critics}")
        if self.utd_ratio < 1 or self.batch_size < 1:
            problems.append("utd_ratio and batch_size must be >= 1")
        if self.init_temperature <= 0:
            problems.append(f"init_temperature must be > 0, got {self.init_temperature}")
        if problems:
            raise ValueError("invalid RLPDConfig: " + "; ".join(problems))


class _LogTemperature(nn.Module):
    init_temperature: float

    @nn.compact
    def __call__(self) -> jax.Array:
        return self.param("log_temperature", lambda _: jnp.log(jnp.asarray(self.init_temperature, jnp.float32)))


class RLPDAgent(flax.struct.PyTreeNode):
    config_class: ClassVar[type] = RLPDConfig
    # Read by the online phase: RLPD learns from the buffer only, with balanced batches.
    offline_pretraining: ClassVar[bool] = False
    online_sampling: ClassVar[str] = "balanced"

    rng: jax.Array
    actor: TrainState
    critic: TrainState
    temperature: TrainState
    target_critic_params: Any
    config: RLPDConfig = flax.struct.field(pytree_node=False)
    action_dim: int = flax.struct.field(pytree_node=False)
    observation_ndim: int = flax.struct.field(pytree_node=False, default=1)

    @classmethod
    def create(cls, seed: int, observation_shape: int | tuple[int, ...], action_dim: int,
               config: RLPDConfig) -> "RLPDAgent":
        rng, actor_key, critic_key, temp_key = jax.random.split(jax.random.PRNGKey(seed), 4)
        example_obs, example_act = example_inputs(observation_shape, action_dim)
        actor_net = TanhGaussianPolicy(config.actor_hidden_dims, action_dim, encoder=config.encoder)
        critic_net = CriticEnsemble(config.critic_hidden_dims, num_critics=config.num_critics,
                                    layer_norm=config.critic_layer_norm, encoder=config.encoder)
        actor = make_train_state(actor_net, actor_key, example_obs, learning_rate=config.learning_rate)
        critic = make_train_state(critic_net, critic_key, example_obs, example_act, learning_rate=config.learning_rate)
        temperature = make_train_state(_LogTemperature(config.init_temperature), temp_key,
                                       learning_rate=config.learning_rate)
        return cls(rng=rng, actor=actor, critic=critic, temperature=temperature, target_critic_params=critic.params,
                   config=config, action_dim=action_dim, observation_ndim=example_obs.ndim - 1)

    @property
    def target_entropy(self) -> float:
        return -self.action_dim / 2 if self.config.target_entropy is None else self.config.target_entropy

    def _alpha(self, temperature_params=None) -> jax.Array:
        params = self.temperature.params if temperature_params is None else temperature_params
        return jnp.exp(self.temperature.apply_fn({"params": params}))

    def _policy(self, actor_params, observations: jax.Array, key: jax.Array) -> tuple[jax.Array, jax.Array]:
        mean, log_std = self.actor.apply_fn({"params": actor_params}, observations)
        return tanh_gaussian_sample(mean, log_std, key)

    def _q(self, critic_params, observations: jax.Array, actions: jax.Array) -> jax.Array:
        return self.critic.apply_fn({"params": critic_params}, observations, actions)

    def critic_loss(self, critic_params, batch: Batch, rng: jax.Array) -> tuple[jax.Array, dict]:
        cfg = self.config
        action_key, subset_key = jax.random.split(rng)
        next_actions, next_log_prob = self._policy(self.actor.params, batch["next_observations"], action_key)
        next_q = self._q(self.target_critic_params, batch["next_observations"], next_actions)
        subset = jax.random.choice(subset_key, cfg.num_critics, (cfg.num_min_critics,), replace=False)
        next_value = next_q[subset].min(0)
        if cfg.backup_entropy:
            next_value = next_value - self._alpha() * next_log_prob
        target = jax.lax.stop_gradient(td_target(batch["rewards"], batch["masks"], next_value, cfg.discount))
        q = self._q(critic_params, batch["observations"], batch["actions"])
        loss = jnp.mean(jnp.square(q - target))
        return loss, {"critic_loss": loss, "q_mean": q.mean(), "q_max": q.max(), "q_min": q.min()}

    def actor_loss(self, actor_params, batch: Batch, rng: jax.Array) -> tuple[jax.Array, dict]:
        actions, log_prob = self._policy(actor_params, batch["observations"], rng)
        q = self._q(self.critic.params, batch["observations"], actions).mean(0)
        loss = jnp.mean(self._alpha() * log_prob - q)
        return loss, {"actor_loss": loss, "entropy": -log_prob.mean()}

    def temperature_loss(self, temperature_params, entropy: jax.Array) -> tuple[jax.Array, dict]:
        alpha = self._alpha(temperature_params)
        loss = alpha * (entropy - self.target_entropy)
        return loss, {"temperature_loss": loss, "temperature": alpha}

    def _critic_step(self, minibatch: Batch, key: jax.Array) -> tuple["RLPDAgent", dict]:
        grads, info = jax.grad(self.critic_loss, has_aux=True)(self.critic.params, minibatch, key)
        critic = self.critic.apply_gradients(grads=grads)
        target = polyak_update(critic.params, self.target_critic_params, self.config.target_update_rate)
        return self.replace(critic=critic, target_critic_params=target), info

    @jax.jit
    def update(self, batch: Batch) -> tuple["RLPDAgent", dict]:
        utd = self.config.utd_ratio
        rows = batch["observations"].shape[0]
        if rows % utd:
            raise ValueError(f"RLPD's update takes utd_ratio * batch_size rows ({utd} minibatches), got {rows}")
        minibatches = jax.tree_util.tree_map(lambda v: v.reshape(utd, rows // utd, *v.shape[1:]), batch)
        rng, critic_key, actor_key = jax.random.split(self.rng, 3)

        def body(agent, inputs):
            return agent._critic_step(*inputs)

        agent, critic_infos = jax.lax.scan(body, self, (minibatches, jax.random.split(critic_key, utd)))
        last = jax.tree_util.tree_map(lambda v: v[-1], minibatches)
        actor_grads, actor_info = jax.grad(agent.actor_loss, has_aux=True)(agent.actor.params, last, actor_key)
        temp_grads, temp_info = jax.grad(agent.temperature_loss, has_aux=True)(
            agent.temperature.params, jax.lax.stop_gradient(actor_info["entropy"]))
        agent = agent.replace(rng=rng, actor=agent.actor.apply_gradients(grads=actor_grads),
                              temperature=agent.temperature.apply_gradients(grads=temp_grads))
        return agent, {**jax.tree_util.tree_map(jnp.mean, critic_infos), **actor_info, **temp_info}

    @jax.jit
    def validation_metrics(self, batch: Batch, rng: jax.Array) -> dict:
        critic_key, actor_key = jax.random.split(rng)
        _, critic_info = self.critic_loss(self.critic.params, batch, critic_key)
        _, actor_info = self.actor_loss(self.actor.params, batch, actor_key)
        return {**critic_info, **actor_info}

    @jax.jit
    def sample_actions(self, observations: jax.Array, rng: jax.Array) -> jax.Array:
        """A stochastic action per observation (exploration and evaluation alike)."""
        actions, _ = self._policy(self.actor.params, observations, rng)
        return jnp.clip(actions, -1.0, 1.0)
