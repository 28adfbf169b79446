"""Pieces every agent shares, so that no agent file re-implements them: optimizer state and steps,
Q aggregation, Polyak target updates, the TD target, IQL's expectile value and critic losses,
Gaussian log-likelihood, and flow matching with Euler sampling."""

from __future__ import annotations

from typing import Any, Callable, Literal

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax
from flax.training.train_state import TrainState

from codrift.networks import CriticEnsemble, ValueNetwork, VelocityField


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


def gradient_step(state: TrainState, loss_fn: Callable[..., tuple[jax.Array, dict]], *args: Any) -> tuple[TrainState, dict]:
    """One optimizer step on `loss_fn(params, *args) -> (loss, info)`."""
    grads, info = jax.grad(loss_fn, has_aux=True)(state.params, *args)
    return state.apply_gradients(grads=grads), info


def expectile_loss(differences: jax.Array, expectile: float) -> jax.Array:
    """IQL's asymmetric square |tau - 1(u < 0)| u^2 on u = Q - V, averaged (Kostrikov et al. 2022)."""
    weight = jnp.where(differences > 0, expectile, 1.0 - expectile)
    return jnp.mean(weight * jnp.square(differences))


def gaussian_log_prob(mean: jax.Array, log_std: jax.Array, actions: jax.Array) -> jax.Array:
    """log N(actions | mean, diag(exp(log_std))^2), summed over the action axis."""
    z = (actions - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * jnp.square(z) - log_std - 0.5 * jnp.log(2.0 * jnp.pi), axis=-1)


def implicit_value_loss(value_apply: Callable, value_params: Any, critic_apply: Callable, target_critic_params: Any,
                        batch: dict[str, jax.Array], expectile: float, q_agg: Literal["mean", "min"]) -> tuple[jax.Array, dict]:
    """IQL's value step: V(s) regresses to an upper expectile of the target critic's Q(s, a) on data actions,
    so no action outside the data is ever queried."""
    q = aggregate_q(critic_apply({"params": target_critic_params}, batch["observations"], batch["actions"]), q_agg)
    v = value_apply({"params": value_params}, batch["observations"])
    loss = expectile_loss(jax.lax.stop_gradient(q) - v, expectile)
    return loss, {"value_loss": loss, "v_mean": v.mean(), "v_max": v.max(), "v_min": v.min()}


def implicit_critic_loss(critic_apply: Callable, critic_params: Any, value_apply: Callable, value_params: Any,
                         batch: dict[str, jax.Array], discount: float) -> tuple[jax.Array, dict]:
    """IQL's critic step: every Q head regresses to r + gamma * mask * V(s')."""
    next_v = value_apply({"params": value_params}, batch["next_observations"])
    target = jax.lax.stop_gradient(td_target(batch["rewards"], batch["masks"], next_v, discount))
    q = critic_apply({"params": critic_params}, batch["observations"], batch["actions"])
    loss = jnp.mean(jnp.square(q - target))
    return loss, {"critic_loss": loss, "q_mean": q.mean(), "q_max": q.max(), "q_min": q.min()}


def flow_matching_loss(velocity_apply: Callable, velocity_params: Any, observations: jax.Array, actions: jax.Array,
                       rng: jax.Array) -> jax.Array:
    """Conditional flow matching on the straight path x_t = (1 - t) x_0 + t a, x_0 ~ N(0, I): the field
    learns E[a - x_0 | s, x_t, t] (FQL's behaviour flow)."""
    noise_key, time_key = jax.random.split(rng)
    noise = jax.random.normal(noise_key, actions.shape)
    times = jax.random.uniform(time_key, actions.shape[:-1] + (1,))
    noisy = (1.0 - times) * noise + times * actions
    velocity = velocity_apply({"params": velocity_params}, observations, noisy, times)
    return jnp.mean(jnp.sum(jnp.square(velocity - (actions - noise)), axis=-1))


def euler_flow_actions(velocity_apply: Callable, velocity_params: Any, observations: jax.Array, noise: jax.Array,
                       num_steps: int) -> jax.Array:
    """Integrate the velocity field from `noise` (t = 0) to t = 1 with `num_steps` Euler steps; clipped
    to the action box. `noise` may carry sample axes beyond the observations' batch shape."""

    def step(i, x):
        times = jnp.full(x.shape[:-1] + (1,), i / num_steps)
        return x + velocity_apply({"params": velocity_params}, observations, x, times) / num_steps

    return jnp.clip(jax.lax.fori_loop(0, num_steps, step, noise), -1.0, 1.0)


def shared_config_problems(config: Any) -> list[str]:
    """What is wrong with the fields agent configs share (those `config` has), one message each."""
    problems = []
    if getattr(config, "q_agg", "mean") not in ("mean", "min"):
        problems.append(f"q_agg must be 'mean' or 'min', got {config.q_agg!r}")
    if getattr(config, "batch_size", 1) < 1:
        problems.append(f"batch_size must be >= 1, got {config.batch_size}")
    if getattr(config, "learning_rate", 1.0) <= 0:
        problems.append(f"learning_rate must be > 0, got {config.learning_rate}")
    if not 0.0 <= getattr(config, "discount", 0.0) <= 1.0:
        problems.append(f"discount must lie in [0, 1], got {config.discount}")
    if not 0.0 < getattr(config, "expectile", 0.5) < 1.0:
        problems.append(f"expectile must lie in (0, 1), got {config.expectile}")
    return problems


def raise_for_problems(config: Any, problems: list[str]) -> None:
    if problems:
        raise ValueError(f"invalid {type(config).__name__}: " + "; ".join(problems))


def make_critic(config: Any, key: jax.Array, example_obs: jax.Array, example_act: jax.Array) -> TrainState:
    """The two-head Q ensemble of every value-based agent, sized by its config's critic fields."""
    network = CriticEnsemble(config.critic_hidden_dims, 2, config.critic_layer_norm, config.encoder)
    return make_train_state(network, key, example_obs, example_act, learning_rate=config.learning_rate)


def make_value(config: Any, key: jax.Array, example_obs: jax.Array) -> TrainState:
    """IQL's state value, the critics' size and normalisation."""
    network = ValueNetwork(config.critic_hidden_dims, config.critic_layer_norm, config.encoder)
    return make_train_state(network, key, example_obs, learning_rate=config.learning_rate)


def make_flow(config: Any, key: jax.Array, example_obs: jax.Array, example_act: jax.Array) -> TrainState:
    """The behaviour flow's velocity field v(s, a_t, t) (FQL, IFQL), sized by the config's actor fields."""
    network = VelocityField(config.actor_hidden_dims, example_act.shape[-1], config.actor_layer_norm, config.encoder)
    return make_train_state(network, key, example_obs, example_act, example_act[..., :1],
                            learning_rate=config.learning_rate)
