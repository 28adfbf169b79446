"""Update steps/s of the CoDrift agent: paper-size (4x512, B=256) and the demo's CPU-sized config.

    python benchmarks/update_speed.py [--steps 20] [--configs paper demo]

Batches are sampled on the device from a random cube-single-shaped dataset (obs 28, action 5), through the
same jit-compiled chunk the training loop uses; compile time is excluded.
"""

from __future__ import annotations

import argparse
import time

import jax
import jax.numpy as jnp
import numpy as np

from codrift.agents.codrift import CoDriftAgent, CoDriftConfig
from codrift.config import DEMO_CONFIG
from codrift.train import make_update_chunk

CONFIGS = {
    "paper": CoDriftConfig(),
    "demo": CoDriftConfig(**DEMO_CONFIG.agent),
}


def measure(config: CoDriftConfig, steps: int, obs_dim: int = 28, action_dim: int = 5) -> float:
    rng = np.random.default_rng(0)
    n = 10_000
    data = {
        "observations": jnp.asarray(rng.normal(size=(n, obs_dim)), jnp.float32),
        "actions": jnp.asarray(rng.uniform(-1, 1, (n, action_dim)), jnp.float32),
        "rewards": -jnp.ones(n), "masks": jnp.ones(n),
        "next_observations": jnp.asarray(rng.normal(size=(n, obs_dim)), jnp.float32),
    }
    agent = CoDriftAgent.create(0, obs_dim, action_dim, config)
    chunk = make_update_chunk(config.batch_size, steps)
    agent, _ = chunk(agent, data, jax.random.PRNGKey(0))
    jax.block_until_ready(agent)
    start = time.perf_counter()
    agent, _ = chunk(agent, data, jax.random.PRNGKey(1))
    jax.block_until_ready(agent)
    return steps / (time.perf_counter() - start)


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--steps", type=int, default=20)
    parser.add_argument("--configs", nargs="+", default=list(CONFIGS), choices=list(CONFIGS))
    args = parser.parse_args()
    print(f"device: {jax.devices()[0].device_kind} ({jax.default_backend()}), jax {jax.__version__}")
    for name in args.configs:
        cfg = CONFIGS[name]
        rate = measure(cfg, args.steps)
        print(f"{name:>6}: actor {cfg.actor_hidden_dims} critic {cfg.critic_hidden_dims} B={cfg.batch_size} "
              f"K={cfg.num_samples}: {rate:8.1f} update steps/s")


if __name__ == "__main__":
    main()
