"""Networks shared by the agents: MLPs, a critic ensemble, a state value, the one-step generator
policy, Gaussian and deterministic tanh actors, and the flow velocity field v(s, a_t, t).

Every observation-taking network has an optional `encoder` (name from `codrift/encoders.py`), applied
to the observations first; each network gets its own encoder, as in FQL's pixel setting."""

from __future__ import annotations

from typing import Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp

from codrift.encoders import make_encoder


def observation_features(encoder: str | None, observations: jax.Array) -> jax.Array:
    """The observations through the named encoder (none: unchanged). Call inside a compact module."""
    module = make_encoder(encoder)
    return observations if module is None else module(observations)


def encode(encoder: str | None, observations: jax.Array, like: jax.Array) -> jax.Array:
    """Observation features (through the named encoder, if any) broadcast to `like`'s leading shape.

    `like` may carry extra sample axes (B, K, d) for observations (B, ...): each state is encoded
    once and its features shared by its K samples. Call inside a compact module."""
    features = observation_features(encoder, observations)
    while features.ndim < like.ndim:
        features = features[..., None, :]
    return jnp.broadcast_to(features, like.shape[:-1] + features.shape[-1:])


class MLP(nn.Module):
    """GELU MLP; `layer_norm` after every hidden layer (FQL uses it in critics, not actors)."""

    hidden_dims: Sequence[int]
    output_dim: int
    layer_norm: bool = False
    final_init_scale: float = 1.0

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for width in self.hidden_dims:
            x = nn.Dense(width, kernel_init=nn.initializers.variance_scaling(1.0, "fan_avg", "uniform"))(x)
            x = nn.gelu(x)
            if self.layer_norm:
                x = nn.LayerNorm()(x)
        init = nn.initializers.variance_scaling(self.final_init_scale, "fan_avg", "uniform")
        return nn.Dense(self.output_dim, kernel_init=init)(x)


class CriticEnsemble(nn.Module):
    """`num_critics` independent Q(s, a) heads evaluated in one vmapped call -> (num_critics, ...)."""

    hidden_dims: Sequence[int]
    num_critics: int = 2
    layer_norm: bool = True
    encoder: str | None = None  # one encoder shared by the ensemble's heads

    @nn.compact
    def __call__(self, observations: jax.Array, actions: jax.Array) -> jax.Array:
        observations = encode(self.encoder, observations, actions)
        ensemble = nn.vmap(
            MLP,
            variable_axes={"params": 0},
            split_rngs={"params": True},
            in_axes=None,
            out_axes=0,
            axis_size=self.num_critics,
        )
        q = ensemble(self.hidden_dims, 1, layer_norm=self.layer_norm)(jnp.concatenate([observations, actions], -1))
        return q[..., 0]


class GeneratorPolicy(nn.Module):
    """One-step stochastic policy a = tanh(f(s, eps)), eps ~ N(0, I_d): one forward pass per action."""

    hidden_dims: Sequence[int]
    action_dim: int
    layer_norm: bool = False
    encoder: str | None = None

    @nn.compact
    def __call__(self, observations: jax.Array, noise: jax.Array) -> jax.Array:
        features = jnp.concatenate([encode(self.encoder, observations, noise), noise], axis=-1)
        return jnp.tanh(MLP(self.hidden_dims, self.action_dim, layer_norm=self.layer_norm)(features))


class ValueNetwork(nn.Module):
    """State value V(s) (IQL's expectile value) -> shape (...,)."""

    hidden_dims: Sequence[int]
    layer_norm: bool = True
    encoder: str | None = None

    @nn.compact
    def __call__(self, observations: jax.Array) -> jax.Array:
        features = observation_features(self.encoder, observations)
        return MLP(self.hidden_dims, 1, layer_norm=self.layer_norm)(features)[..., 0]


class DeterministicActor(nn.Module):
    """a = tanh(f(s)): TD3+BC / ReBRAC's actor."""

    hidden_dims: Sequence[int]
    action_dim: int
    layer_norm: bool = False
    encoder: str | None = None

    @nn.compact
    def __call__(self, observations: jax.Array) -> jax.Array:
        features = observation_features(self.encoder, observations)
        return jnp.tanh(MLP(self.hidden_dims, self.action_dim, layer_norm=self.layer_norm)(features))


class GaussianActor(nn.Module):
    """N(tanh(f(s)), diag(exp(log_std))) with a learned state-independent log std -> (mean, log_std).

    The mean is squashed so that acting with it stays in the action box; the log-likelihood is taken
    on the unsquashed Gaussian (no tanh change of variables), which suits data clipped to +-(1-1e-5)."""

    hidden_dims: Sequence[int]
    action_dim: int
    layer_norm: bool = False
    encoder: str | None = None
    log_std_range: tuple[float, float] = (-5.0, 2.0)

    @nn.compact
    def __call__(self, observations: jax.Array) -> tuple[jax.Array, jax.Array]:
        features = observation_features(self.encoder, observations)
        mean = jnp.tanh(MLP(self.hidden_dims, self.action_dim, layer_norm=self.layer_norm)(features))
        log_std = self.param("log_std", nn.initializers.zeros, (self.action_dim,))
        return mean, jnp.broadcast_to(jnp.clip(log_std, *self.log_std_range), mean.shape)


class VelocityField(nn.Module):
    """Flow-matching velocity v(s, a_t, t) -> (..., action_dim); `times` has shape (..., 1).

    `noisy_actions` may carry extra sample axes beyond the observations' batch shape (as in `encode`)."""

    hidden_dims: Sequence[int]
    action_dim: int
    layer_norm: bool = False
    encoder: str | None = None

    @nn.compact
    def __call__(self, observations: jax.Array, noisy_actions: jax.Array, times: jax.Array) -> jax.Array:
        features = encode(self.encoder, observations, noisy_actions)
        times = jnp.broadcast_to(times, noisy_actions.shape[:-1] + (1,))
        inputs = jnp.concatenate([features, noisy_actions, times], axis=-1)
        return MLP(self.hidden_dims, self.action_dim, layer_norm=self.layer_norm)(inputs)


class TanhGaussianPolicy(nn.Module):
    """Gaussian policy squashed by tanh (SAC, RLPD): returns the pre-tanh mean and log std, which
    `tanh_gaussian_sample` turns into actions and their log-probabilities."""

    hidden_dims: Sequence[int]
    action_dim: int
    log_std_min: float = -20.0
    log_std_max: float = 2.0
    layer_norm: bool = False
    encoder: str | None = None

    @nn.compact
    def __call__(self, observations: jax.Array) -> tuple[jax.Array, jax.Array]:
        features = observation_features(self.encoder, observations)
        out = MLP(self.hidden_dims, 2 * self.action_dim, layer_norm=self.layer_norm)(features)
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, self.log_std_min, self.log_std_max)


def tanh_gaussian_sample(mean: jax.Array, log_std: jax.Array, key: jax.Array) -> tuple[jax.Array, jax.Array]:
    """A reparameterised sample a = tanh(mean + std * eps) and log pi(a) with the tanh correction."""
    eps = jax.random.normal(key, mean.shape)
    pre_tanh = mean + jnp.exp(log_std) * eps
    gaussian_log_prob = -0.5 * jnp.square(eps) - log_std - 0.5 * jnp.log(2.0 * jnp.pi)
    # log(1 - tanh(x)^2) written so that it stays finite for large |x|.
    log_det = 2.0 * (jnp.log(2.0) - pre_tanh - jax.nn.softplus(-2.0 * pre_tanh))
    return jnp.tanh(pre_tanh), jnp.sum(gaussian_log_prob - log_det, axis=-1)
