"""Policy evaluation in the real environment, and the OGBench protocol score."""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

Policy = Callable[[np.ndarray, int], np.ndarray]  # (observation, step seed) -> action


def make_policy(agent, seed: int) -> Policy:
    """An agent's `sample_actions` as a `Policy`: the step seed picks the noise, so runs repeat."""
    import jax
    import jax.numpy as jnp

    base = jax.random.PRNGKey(seed)

    def policy(observation: np.ndarray, step_seed: int) -> np.ndarray:
        key = jax.random.fold_in(base, step_seed)
        return np.asarray(agent.sample_actions(jnp.asarray(observation, jnp.float32), key))

    return policy


def evaluate(policy: Policy, env, num_episodes: int, seed: int = 0, task=None) -> dict[str, float]:
    """Run `num_episodes` episodes; success is `info['success']` at each episode's end. With a
    `task` (a `TaskSpec`) whose score is D4RL's, the mean normalized return is added."""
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
    result = {
        "success": float(np.mean(successes)),
        "return": float(np.mean(returns)),
        "episode_length": float(np.mean(lengths)),
        "episodes": float(num_episodes),
    }
    if task is not None and task.score_kind == "d4rl_normalized":
        result["normalized_return"] = d4rl_normalized_score(result["return"], task.reference_min, task.reference_max)
    return result


def d4rl_normalized_score(episode_return: float, reference_min: float, reference_max: float) -> float:
    """D4RL's normalized score, 100 * (R - R_random) / (R_expert - R_random)."""
    return 100.0 * (episode_return - reference_min) / (reference_max - reference_min)


def ogbench_score(successes: Sequence[float], last: int = 3) -> float:
    """FQL's OGBench protocol: the mean success of the last three evaluations, in percent."""
    if not successes:
        raise ValueError("no evaluation was run, so there is no protocol score")
    return 100.0 * float(np.mean(list(successes)[-last:]))


def task_score(task, evaluations: Sequence[dict[str, float]]) -> float:
    """The protocol score of a run from its evaluations (`task` is its `TaskSpec`): OGBench averages the
    last three evaluations' success; D4RL reports the final evaluation (success, or normalized return)."""
    if not evaluations:
        raise ValueError("no evaluation was run, so there is no protocol score")
    if task.suite.startswith("d4rl"):
        final = evaluations[-1]
        return float(final["normalized_return"]) if task.score_kind == "d4rl_normalized" else 100.0 * final["success"]
    return ogbench_score([e["success"] for e in evaluations])
