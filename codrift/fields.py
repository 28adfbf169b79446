"""The CoDrift displacement fields: pure, jit-able JAX functions.

Every field is built from one kernel mean-shift with a Laplace kernel,

    mean_shift(x, Y) = sum_j w_j (y_j - x),   w = softmax_j(-||x - y_j||_2 / tau),

and a drift is attraction towards positives minus repulsion from negatives. A generated
action is never one of its own negatives. Shapes are part of the contract:

    generated     (B, K, d)  K generated actions for each of the B states of a batch
    data_actions  (B, d)     the dataset action of each state
    value_grad    (B, K, d)  grad_a Q(s, a) at each generated action

Softmaxes are taken in the log domain so that distant points (tiny kernel values that would
underflow to zero in float32) and very small temperatures stay finite, and the distance uses
a safe square root so that coincident points have finite gradients.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

Array = jax.Array


def _safe_sqrt(squared: Array) -> Array:
    """sqrt with a zero (not NaN) gradient at 0: coincident points are common (self, duplicates)."""
    positive = squared > 0.0
    return jnp.where(positive, jnp.sqrt(jnp.where(positive, squared, 1.0)), 0.0)


def _safe_norm(diff: Array) -> Array:
    return _safe_sqrt(jnp.sum(jnp.square(diff), axis=-1))


def _masked_softmax(logits: Array, mask: Array | None) -> Array:
    """Softmax over the last axis restricted to `mask`; all-zero weights where nothing is usable."""
    if mask is None:
        mask = jnp.ones(logits.shape, dtype=bool)
    else:
        mask = jnp.broadcast_to(mask, logits.shape)
    top = jnp.max(jnp.where(mask, logits, -jnp.inf), axis=-1, keepdims=True)
    top = jnp.where(jnp.isfinite(top), top, 0.0)
    kernel = jnp.where(mask, jnp.exp(jnp.where(mask, logits - top, 0.0)), 0.0)
    total = jnp.sum(kernel, axis=-1, keepdims=True)
    return kernel / jnp.where(total > 0.0, total, 1.0)


def mean_shift(x: Array, refs: Array, tau: float, mask: Array | None = None) -> Array:
    """Laplace-kernel mean shift of `x` (..., d) towards `refs` (..., N, d).

    `mask` (..., N) marks the usable references; with none usable the shift is exactly zero.
    """
    diff = refs - x[..., None, :]
    logits = -_safe_norm(diff) / tau
    weights = _masked_softmax(logits, mask)
    return jnp.sum(weights[..., None] * diff, axis=-2)


def _set_mean_shift(x: Array, refs: Array, tau: float, mask: Array | None = None) -> Array:
    """`mean_shift` of every query in `x` (..., M, d) towards one shared set `refs` (..., N, d),
    with `mask` (..., M, N). Distances come from a matrix product, so no (M, N, d) array is
    built: this is what keeps the marginal field (M = N = batch) cheap."""
    squared = (
        jnp.sum(jnp.square(x), -1)[..., :, None]
        + jnp.sum(jnp.square(refs), -1)[..., None, :]
        - 2.0 * jnp.einsum("...md,...nd->...mn", x, refs)
    )
    logits = -_safe_sqrt(jnp.maximum(squared, 0.0)) / tau
    weights = _masked_softmax(logits, mask)
    # sum_j w_j (y_j - x) = W @ Y - x * sum_j w_j  (the sum is 0 when nothing is usable)
    return jnp.einsum("...mn,...nd->...md", weights, refs) - x * jnp.sum(weights, -1, keepdims=True)


def drift(
    x: Array,
    positives: Array,
    negatives: Array,
    tau: float,
    pos_mask: Array | None = None,
    neg_mask: Array | None = None,
) -> Array:
    """Attraction to `positives` minus repulsion from `negatives`, each its own softmax."""
    return mean_shift(x, positives, tau, pos_mask) - mean_shift(x, negatives, tau, neg_mask)


def conditional_field(generated: Array, data_actions: Array, tau: float, repulsion: bool = True) -> Array:
    """Per state: attraction to its dataset action, repulsion from its other K-1 generated actions."""
    num_samples = generated.shape[1]
    # With a single positive the softmax weight is 1, so the attraction is exactly a_i - x.
    attraction = data_actions[:, None, :] - generated
    if not repulsion:
        return attraction
    not_self = ~jnp.eye(num_samples, dtype=bool)
    return attraction - _set_mean_shift(generated, generated, tau, not_self)


def marginal_field(generated: Array, data_actions: Array, tau: float, repulsion: bool = True) -> Array:
    """Pooled over the batch: attraction to all B dataset actions, repulsion from the other states'
    generated actions that share this particle's noise index k."""
    batch, num_samples, dim = generated.shape
    flat = generated.reshape(batch * num_samples, dim)
    attraction = _set_mean_shift(flat, data_actions, tau).reshape(generated.shape)
    if not repulsion:
        return attraction
    # For noise index k the queries and the negatives are the same set generated[:, k].
    by_noise_index = jnp.swapaxes(generated, 0, 1)  # (K, B, d)
    other_state = ~jnp.eye(batch, dtype=bool)
    repulsion_shift = _set_mean_shift(by_noise_index, by_noise_index, tau, other_state)
    return attraction - jnp.swapaxes(repulsion_shift, 0, 1)


def codrift_field(
    generated: Array,
    data_actions: Array,
    value_grad: Array,
    alpha: float,
    lam: float,
    tau: float,
    repulsion: bool = True,
) -> Array:
    """V = alpha*lam*conditional + alpha*(1-lam)*marginal + value_grad, shape (B, K, d).

    A term whose weight is a Python zero is skipped, so the lambda = 0 and lambda = 1
    ablations cost nothing for the field they switch off.
    """
    field = value_grad
    conditional_weight = alpha * lam
    marginal_weight = alpha * (1.0 - lam)
    if not (isinstance(conditional_weight, (int, float)) and conditional_weight == 0):
        field = field + conditional_weight * conditional_field(generated, data_actions, tau, repulsion)
    if not (isinstance(marginal_weight, (int, float)) and marginal_weight == 0):
        field = field + marginal_weight * marginal_field(generated, data_actions, tau, repulsion)
    return field
