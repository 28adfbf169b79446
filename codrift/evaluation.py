"""Policy evaluation in the real environment, and the OGBench protocol score."""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

Policy = Callable[[np.ndarray, int], np.ndarray]  # (observation, step seed) -> action


def evaluate(policy: Policy, env, num_episodes: int, seed: int = 0) -> dict[str, float]:
    """Run `num_episodes` episodes; success is `info['success']` at each episode's end."""
    successes, returns, lengths = [], [], []
    for episode in range(num_episodes):
        observation, info = env.reset(seed=seed + episode)
        done, total, steps = False, 0.0, 0
        while not done:
            action = np.asarray(policy(observation, seed * 1_000_003 + episode * 10_007 + steps))
            observation, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            total += float(reward)
            steps += 1
        successes.append(float(info.get("success", 0.0)))
        returns.append(total)
        lengths.append(steps)
    return {
        "success": float(np.mean(successes)),
        "return": float(np.mean(returns)),
        "episode_length": float(np.mean(lengths)),
        "episodes": float(num_episodes),
    }


def ogbench_score(successes: Sequence[float], last: int = 3) -> float:
    """FQL's OGBench protocol: the mean success of the last three evaluations, in percent."""
    if not successes:
        raise ValueError("no evaluation was run, so there is no protocol score")
    return 100.0 * float(np.mean(list(successes)[-last:]))
