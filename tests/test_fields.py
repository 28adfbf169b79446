import jax
import jax.numpy as jnp
import numpy as np
import pytest

from codrift import fields

jax.config.update("jax_enable_x64", False)


def loop_mean_shift(x, refs, tau, usable=None):
    """Direct float64 loop of sum_j w_j (y_j - x), w = softmax(-||x - y_j|| / tau)."""
    refs = [r for j, r in enumerate(refs) if usable is None or usable[j]]
    if not refs:
        return np.zeros_like(x)
    refs = np.asarray(refs, np.float64)
    dist = np.linalg.norm(refs - x, axis=-1)
    w = np.exp(-(dist - dist.min()) / tau)
    w /= w.sum()
    return (w[:, None] * (refs - x)).sum(0)


def loop_conditional(gen, data, tau, repulsion=True):
    B, K, _ = gen.shape
    out = np.zeros_like(gen)
    for i in range(B):
        for k in range(K):
            out[i, k] = data[i] - gen[i, k]
            if repulsion:
                out[i, k] -= loop_mean_shift(gen[i, k], gen[i], tau, [l != k for l in range(K)])
    return out


def loop_marginal(gen, data, tau, repulsion=True):
    B, K, _ = gen.shape
    out = np.zeros_like(gen)
    for i in range(B):
        for k in range(K):
            out[i, k] = loop_mean_shift(gen[i, k], data, tau)
            if repulsion:
                out[i, k] -= loop_mean_shift(gen[i, k], gen[:, k], tau, [j != i for j in range(B)])
    return out


def random_problem(seed, B=5, K=4, d=3):
    rng = np.random.default_rng(seed)
    return rng.uniform(-1, 1, (B, K, d)), rng.uniform(-1, 1, (B, d)), rng.normal(size=(B, K, d))


@pytest.mark.parametrize("tau", [0.05, 0.3, 2.0])
def test_mean_shift_matches_loop(tau):
    rng = np.random.default_rng(0)
    x, refs = rng.normal(size=(4, 3)), rng.normal(size=(4, 6, 3))
    mask = rng.random((4, 6)) > 0.3
    got = fields.mean_shift(jnp.asarray(x, jnp.float32), jnp.asarray(refs, jnp.float32), tau, jnp.asarray(mask))
    want = np.stack([loop_mean_shift(x[i], refs[i], tau, mask[i]) for i in range(4)])
    np.testing.assert_allclose(np.asarray(got), want, atol=1e-5)


@pytest.mark.parametrize("B,K", [(5, 4), (1, 4), (5, 1), (1, 1)])
@pytest.mark.parametrize("repulsion", [True, False])
def test_conditional_and_marginal_match_loops(B, K, repulsion):
    gen, data, _ = random_problem(1, B, K)
    g32, d32 = jnp.asarray(gen, jnp.float32), jnp.asarray(data, jnp.float32)
    cond = fields.conditional_field(g32, d32, 0.2, repulsion)
    marg = fields.marginal_field(g32, d32, 0.2, repulsion)
    assert cond.shape == marg.shape == (B, K, 3)
    np.testing.assert_allclose(np.asarray(cond), loop_conditional(gen, data, 0.2, repulsion), atol=2e-5)
    np.testing.assert_allclose(np.asarray(marg), loop_marginal(gen, data, 0.2, repulsion), atol=2e-5)


def test_codrift_field_composition_and_ablations():
    gen, data, vg = (jnp.asarray(a, jnp.float32) for a in random_problem(2))
    cond = fields.conditional_field(gen, data, 0.3)
    marg = fields.marginal_field(gen, data, 0.3)
    full = fields.codrift_field(gen, data, vg, 2.0, 0.25, 0.3)
    np.testing.assert_allclose(full, 2.0 * 0.25 * cond + 2.0 * 0.75 * marg + vg, atol=1e-5)
    np.testing.assert_allclose(fields.codrift_field(gen, data, vg, 2.0, 1.0, 0.3), 2.0 * cond + vg, atol=1e-5)
    np.testing.assert_allclose(fields.codrift_field(gen, data, vg, 2.0, 0.0, 0.3), 2.0 * marg + vg, atol=1e-5)
    np.testing.assert_allclose(fields.codrift_field(gen, data, vg, 0.0, 0.5, 0.3), vg, atol=1e-6)


def test_single_positive_is_plain_attraction():
    x = jnp.array([[0.3, -0.2]])
    y = jnp.array([[[1.0, 1.0]]])
    np.testing.assert_allclose(fields.mean_shift(x, y, 0.1), y[:, 0] - x, atol=1e-6)


def test_drift_is_antisymmetric_and_zero_for_equal_sets():
    rng = np.random.default_rng(3)
    x = jnp.asarray(rng.normal(size=(6, 4)), jnp.float32)
    p = jnp.asarray(rng.normal(size=(6, 5, 4)), jnp.float32)
    q = jnp.asarray(rng.normal(size=(6, 7, 4)), jnp.float32)
    np.testing.assert_allclose(fields.drift(x, p, q, 0.5), -fields.drift(x, q, p, 0.5), atol=1e-6)
    np.testing.assert_allclose(fields.drift(x, p, p, 0.5), 0.0, atol=1e-6)


def test_self_is_never_a_negative():
    # Two particles: each one's only negative is the other, so repulsion points exactly away from it.
    gen = jnp.array([[[0.0, 0.0], [1.0, 0.0]]])
    data = jnp.array([[0.5, 0.0]])
    cond = fields.conditional_field(gen, data, 0.1)
    np.testing.assert_allclose(cond[0, 0], (data[0] - gen[0, 0]) - (gen[0, 1] - gen[0, 0]), atol=1e-6)
    np.testing.assert_allclose(cond[0, 1], (data[0] - gen[0, 1]) - (gen[0, 0] - gen[0, 1]), atol=1e-6)
    # K = 1: no other particle, repulsion is exactly zero.
    np.testing.assert_array_equal(fields.conditional_field(gen[:, :1], data, 0.1), data[:, None] - gen[:, :1])
    # B = 1: no other state, so the marginal repulsion vanishes too.
    np.testing.assert_allclose(fields.marginal_field(gen[:, :1], data, 0.1), data[:, None] - gen[:, :1], atol=1e-6)


def test_no_usable_reference_gives_exact_zero():
    x = jnp.ones((3, 2))
    refs = jnp.zeros((3, 4, 2))
    out = fields.mean_shift(x, refs, 0.1, jnp.zeros((3, 4), bool))
    assert np.all(np.asarray(out) == 0.0)


@pytest.mark.parametrize("tau", [1e-6, 1e-3, 1e3, 1e6])
def test_extreme_temperatures_and_far_points_are_finite(tau):
    gen, data, vg = random_problem(4)
    gen = jnp.asarray(gen * 1e3, jnp.float32)  # far apart: float32 kernels would underflow
    data = jnp.asarray(data, jnp.float32)
    out = fields.codrift_field(gen, data, jnp.asarray(vg, jnp.float32), 1.0, 0.5, tau)
    assert np.all(np.isfinite(np.asarray(out)))
    # Tiny tau: the mean shift picks the nearest reference.
    if tau <= 1e-3:
        x = jnp.array([[0.0, 0.0]])
        refs = jnp.array([[[1.0, 0.0], [3.0, 0.0]]])
        np.testing.assert_allclose(fields.mean_shift(x, refs, tau), [[1.0, 0.0]], atol=1e-5)


def test_gradients_are_finite_at_coincident_points():
    gen = jnp.zeros((3, 4, 2))  # every particle coincides with every other and with the data
    data = jnp.zeros((3, 2))

    def loss(g):
        v = fields.codrift_field(g, data, jnp.zeros_like(g), 1.0, 0.5, 0.1)
        return jnp.sum(v ** 2) + jnp.sum(fields.mean_shift(g[:, 0], g, 0.1) ** 2)

    grads = jax.grad(loss)(gen)
    assert np.all(np.isfinite(np.asarray(grads)))
    tiny = jax.grad(lambda g: jnp.sum(fields.marginal_field(g, data, 1e-6) ** 2))(gen + 1e-3)
    assert np.all(np.isfinite(np.asarray(tiny)))


def test_fields_jit():
    gen, data, vg = (jnp.asarray(a, jnp.float32) for a in random_problem(5))
    jitted = jax.jit(fields.codrift_field, static_argnums=(3, 4, 5))
    np.testing.assert_allclose(jitted(gen, data, vg, 1.0, 0.5, 0.2), fields.codrift_field(gen, data, vg, 1.0, 0.5, 0.2),
                               atol=1e-6)
