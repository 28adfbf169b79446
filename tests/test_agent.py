"""The agent on a one-step offline problem with a known answer.

States are random; the data holds two action modes in equal shares, a good one (reward 1) and a
bad one (reward 0), and every transition is terminal. Behaviour cloning must reproduce the 50/50
mix; CoDrift's value field must move the policy onto the good mode.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from codrift.agents.codrift import CoDriftAgent, CoDriftConfig
from codrift.train import make_update_chunk

GOOD, BAD = np.array([0.6, 0.6]), np.array([-0.6, -0.6])
SMALL = dict(actor_hidden_dims=(64, 64), critic_hidden_dims=(64, 64), batch_size=64, num_samples=8,
             learning_rate=1e-3, temperature=0.1)


def bimodal_data(n=2048, seed=0, good_fraction=0.5):
    rng = np.random.default_rng(seed)
    good = rng.random(n) < good_fraction
    actions = np.where(good[:, None], GOOD, BAD) + rng.normal(0, 0.05, (n, 2))
    obs = rng.normal(size=(n, 3))
    return {
        "observations": jnp.asarray(obs, jnp.float32),
        "actions": jnp.asarray(np.clip(actions, -0.99, 0.99), jnp.float32),
        "rewards": jnp.asarray(good, jnp.float32),
        "masks": jnp.zeros(n, jnp.float32),
        "next_observations": jnp.asarray(obs, jnp.float32),
    }


def train_agent(config: CoDriftConfig, steps=1500, seed=0, agent_cls=CoDriftAgent, data=None):
    data = bimodal_data() if data is None else data
    agent = agent_cls.create(seed, 3, 2, config)
    chunk = make_update_chunk(config.batch_size, 500)
    key = jax.random.PRNGKey(seed)
    for _ in range(steps // 500):
        key, sub = jax.random.split(key)
        agent, info = chunk(agent, data, sub)
    return agent, data, info


def good_mode_share(agent, data, seed=1):
    actions = np.asarray(agent.sample_actions(data["observations"][:512], jax.random.PRNGKey(seed)))
    return float(np.mean(np.linalg.norm(actions - GOOD, axis=-1) < np.linalg.norm(actions - BAD, axis=-1)))


def test_codrift_picks_the_good_mode():
    agent, data, info = train_agent(CoDriftConfig(alpha=1.0, lam=0.5, **SMALL))
    share = good_mode_share(agent, data)
    assert share > 0.9, (share, info)
    # and it stays on the data's support instead of running off to the action bounds
    actions = np.asarray(agent.sample_actions(data["observations"][:512], jax.random.PRNGKey(2)))
    assert np.median(np.linalg.norm(actions - GOOD, axis=-1)) < 0.35


@pytest.mark.parametrize("lam", [0.5, 1.0])
def test_behaviour_dominated_settings_keep_the_data_mix(lam):
    # alpha so large that grad Q is negligible: the drift alone must reproduce the 50/50 modes.
    agent, data, _ = train_agent(CoDriftConfig(alpha=1e4, lam=lam, **SMALL))
    share = good_mode_share(agent, data)
    assert 0.25 < share < 0.75, share


def test_sample_actions_in_bounds_and_shapes():
    agent = CoDriftAgent.create(0, 3, 2, CoDriftConfig(**SMALL))
    obs = jnp.asarray(np.random.default_rng(0).normal(size=(7, 5, 3)) * 100, jnp.float32)
    actions = np.asarray(agent.sample_actions(obs, jax.random.PRNGKey(0)))
    assert actions.shape == (7, 5, 2)
    assert np.all(np.abs(actions) <= 1.0)


def test_same_seed_same_numbers():
    config = CoDriftConfig(**SMALL)
    a1, _, i1 = train_agent(config, steps=500, seed=3)
    a2, _, i2 = train_agent(config, steps=500, seed=3)
    for k in i1:
        assert float(i1[k]) == float(i2[k]), k
    leaves1, leaves2 = jax.tree_util.tree_leaves(a1.actor.params), jax.tree_util.tree_leaves(a2.actor.params)
    assert all(np.array_equal(x, y) for x, y in zip(leaves1, leaves2))
    a3, _, i3 = train_agent(config, steps=500, seed=4)
    assert float(i3["critic_loss"]) != float(i1["critic_loss"])


def test_invalid_config_is_refused():
    with pytest.raises(ValueError, match="lam"):
        CoDriftConfig(lam=1.5)
    with pytest.raises(ValueError, match="q_agg"):
        CoDriftConfig(q_agg="max")
    with pytest.raises(ValueError, match="temperature"):
        CoDriftConfig(temperature=0.0)


def test_ablation_switches_run():
    for extra in (dict(repulsion=False), dict(normalize_value=True), dict(lam=0.0), dict(q_agg="min")):
        agent, _, info = train_agent(CoDriftConfig(**{**SMALL, **extra}), steps=500)
        assert all(np.isfinite(float(v)) for v in info.values()), extra
