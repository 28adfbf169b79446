"""The online phase: after offline training, the same agent keeps training with the same update
while it interacts with the environment (the paper's offline-to-online setting).

Each online step acts once in a training environment with the agent's stochastic policy, stores
the transition (mask = 1 - terminated: a time limit is not a termination), then runs one update
on a batch from the replay buffer (`codrift/data/replay.py`: the offline dataset, never evicted,
plus the online transitions). An agent whose config has `utd_ratio` (RLPD) gets that many
minibatches per step. Steps are numbered globally in every log: offline steps + online step.

Outputs in the run directory, besides the offline loop's: `online.{jsonl,csv}` (update metrics and
throughput every log interval), `episodes.{jsonl,csv}` (each finished training episode: success,
return, length), evaluations in `eval.jsonl` (one right before the online phase, then every eval
interval), and `replay/` (the online transitions as append-only chunks and one small state file
per checkpoint).

Resume. A checkpoint of the online phase is the agent (Orbax, as offline), the replay chunks up
to that step and a state file with the running episode: its reset seed and the actions taken so
far. A resumed run rebuilds the buffer from the chunks and brings its environment back to the
exact state by resetting with that seed and replaying those actions (MuJoCo is deterministic), so
the buffer, the environment step count and every random draw (keys and batch indices are
functions of the step) match an uninterrupted run. Rows logged after the checkpoint but before
the kill are kept and not written twice.
"""

from __future__ import annotations

import dataclasses
import time
import warnings
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from codrift.checkpoints import save_checkpoint
from codrift.config import TrainConfig
from codrift.data.dataset import Dataset
from codrift.data.replay import (ReplayBuffer, chunk_ranges, fingerprint, restore_online, save_online_chunk,
                                 save_state)
from codrift.data.sources import make_eval_env
from codrift.evaluation import evaluate, make_policy, task_score
from codrift.records import MetricsLog, read_jsonl
from codrift.tasks import TaskSpec

# Training episodes are reset with seeds from here on, so they never repeat evaluation's (seed + i).
TRAIN_EPISODE_SEED = 1_000_000
STATES_TO_KEEP = 3  # as many as Orbax checkpoints (codrift/checkpoints.py)


def resolve_schedule(config: TrainConfig, task: TaskSpec, agent_cls: type) -> TrainConfig:
    """`config.resolve(task)` plus the online phase's rules: agents that learn from the buffer only
    (RLPD) get 0 offline steps; agents needing data next actions and pixel tasks have no online
    phase; a bounded online buffer must outlast a checkpoint interval."""
    if not getattr(agent_cls, "offline_pretraining", True):
        if config.steps not in (None, 0):
            raise ValueError(f"{agent_cls.__name__} is trained without offline pre-training; pass --steps 0 "
                             f"(got --steps {config.steps}) and --online-steps")
        config = config.replace(steps=0)
    config = config.resolve(task)
    # Checked here, at start-up, rather than when the online phase begins after the offline one.
    if config.online_steps and getattr(agent_cls, "needs_next_actions", False):
        raise ValueError(f"agent {config.agent_name!r} needs the data's next action for each transition, which "
                         "online transitions do not have; train it offline only, or use codrift or rlpd online")
    if config.online_steps and task.visual:
        raise ValueError(f"{task.name}: the online phase supports state observations only (the paper's 15 "
                         "offline-to-online tasks are all state-based); train pixel tasks offline")
    capacity = config.online_capacity
    if config.online_steps and capacity is not None and capacity < config.checkpoint_interval:
        raise ValueError(f"online_capacity {capacity} is smaller than the checkpoint interval "
                         f"{config.checkpoint_interval}: rows would be evicted before they are saved; "
                         "raise --online-capacity or lower --checkpoint-interval")
    return config


def online_reward(task: TaskSpec, reward: float) -> float:
    """The environment's reward on the dataset's scale: FQL's D4RL AntMaze data uses r - 1
    (shared/notes/benchmark-facts.md), so online rewards are shifted the same way."""
    return reward - 1.0 if task.suite == "d4rl-antmaze" else reward


def _state_path(replay_dir: Path, step: int) -> Path:
    return replay_dir / f"state-{step:010d}.npz"


def check_resumable(run_dir: Path, config: TrainConfig, start: int) -> None:
    """Refuse to resume an online phase that began after another number of offline steps."""
    path = _state_path(run_dir / "replay", start)
    if start <= config.steps or not config.online_steps:
        if start > config.steps:
            raise ValueError(f"{run_dir} holds a checkpoint of step {start}, past the {config.steps} offline steps, "
                             "but no online phase was asked for; pass the run's --online-steps and --steps")
        return
    if not path.exists():
        raise FileNotFoundError(f"{run_dir}: checkpoint {start} belongs to the online phase but {path} is missing; "
                                "the run directory is incomplete")
    with np.load(path) as state:
        offline_steps = int(state["offline_steps"])
    if offline_steps != config.steps:
        raise ValueError(f"{run_dir}: its online phase began after {offline_steps} offline steps, not {config.steps}; "
                         f"pass --steps {offline_steps} to continue it")


@dataclasses.dataclass
class _Episode:
    index: int = 0  # training episodes begun so far, minus one: this one's number
    actions: list = dataclasses.field(default_factory=list)
    total: float = 0.0

    @property
    def seed(self) -> int:
        return TRAIN_EPISODE_SEED + self.index


class _Window:
    """Update metrics between two log rows, summed on the host at log and checkpoint time."""

    def __init__(self, sums: dict[str, float] | None = None, count: int = 0) -> None:
        self.pending: list[dict] = []
        self.sums, self.count = dict(sums or {}), count

    def settle(self) -> None:
        for info in jax.device_get(self.pending):
            for key, value in info.items():
                self.sums[key] = self.sums.get(key, 0.0) + float(value)
            self.count += 1
        self.pending = []

    def mean(self) -> dict[str, float]:
        self.settle()
        return {k: v / max(self.count, 1) for k, v in self.sums.items()}


def _logged_after(run_dir: Path, stream: str, step: int) -> dict[int, dict]:
    return {row["step"]: row for row in read_jsonl(run_dir / f"{stream}.jsonl") if row["step"] > step}


def run_online_phase(config: TrainConfig, task: TaskSpec, agent, eval_env, offline: Dataset, run_dir: Path,
                     log: MetricsLog, evals: list[dict[str, Any]], start: int) -> tuple[Any, dict[str, Any]]:
    """Train `agent` online from global step `start` (>= config.steps) to steps + online_steps.

    `evals` (the run's evaluations up to `start`) is extended in place; returns the agent and the
    summary fields of the online phase."""
    from tqdm.auto import tqdm

    offline_steps, online_steps = config.steps, config.online_steps
    replay_dir, checkpoint_dir = run_dir / "replay", run_dir / "checkpoints"
    buffer = ReplayBuffer(offline, config.online_capacity or online_steps)
    sampling = config.online_sampling or getattr(type(agent), "online_sampling", "uniform")
    rows_per_update = agent.config.batch_size * getattr(agent.config, "utd_ratio", 1)
    offline_fingerprint = fingerprint(offline)
    env = make_eval_env(task, config.dataset_dir)  # its own: an evaluation must not cut a training episode short

    done = start - offline_steps  # online steps already taken
    episode, window = _Episode(), _Window()
    if done > 0:
        with np.load(_state_path(replay_dir, start)) as state:
            if str(state["offline_fingerprint"]) != offline_fingerprint:
                raise ValueError(f"{run_dir}: the offline dataset differs from the one this run's buffer began with; "
                                 "use the same dataset (--dataset-dir, --dataset-episodes) to resume")
            episode = _Episode(int(state["episode_index"]), list(state["episode_actions"]),
                               float(state["episode_return"]))
            window = _Window(dict(zip(state["window_keys"].tolist(), state["window_sums"].tolist())),
                             int(state["window_count"]))
    restore_online(replay_dir, buffer, done)  # with done == 0: drops chunks of an earlier, unfinished try
    for stale in replay_dir.glob("state-*.npz"):  # states past the checkpoint resumed from
        if int(stale.stem.removeprefix("state-")) > start:
            stale.unlink()
    observation = _restart_episode(env, episode, buffer)

    logged = {stream: _logged_after(run_dir, stream, start) for stream in ("online", "episodes", "eval")}

    def write(stream: str, step: int, row: dict[str, float]) -> None:
        if step not in logged[stream]:  # rows written before a kill are kept, not repeated
            log.write(stream, step, row)

    def evaluate_at(step: int) -> None:
        result = logged["eval"].get(step)
        if result is None:
            result = evaluate(make_policy(agent, config.seed + step), eval_env, config.eval_episodes, seed=config.seed,
                              task=task)
            log.write("eval", step, result)
        result = {k: v for k, v in result.items() if k != "step"}
        evals.append({"step": step, **result})

    if done == 0 and config.eval_episodes and not any(e["step"] == offline_steps for e in evals):
        evaluate_at(offline_steps)  # the score the online phase starts from (no offline phase: the initial policy)

    action_key = jax.random.fold_in(jax.random.PRNGKey(config.seed), 0x0111E)
    balanced = sampling == "balanced"
    compile_start = time.time()
    if done < online_steps:  # compile outside the timed loop; the results are discarded (pure functions)
        warm_batch = buffer.sample(rows_per_update, np.random.default_rng(0), balanced)
        jax.block_until_ready(agent.update({k: jnp.asarray(v) for k, v in warm_batch.items()}))
        jax.block_until_ready(agent.sample_actions(jnp.asarray(observation, jnp.float32), action_key))
    compile_time = time.time() - compile_start
    loop_time, env_time, steps_this_process = 0.0, 0.0, 0
    with tqdm(total=online_steps, initial=done, desc=f"{task.name} online", unit="step",
              disable=not config.progress) as bar:
        while done < online_steps:
            t0 = time.time()
            action = np.asarray(agent.sample_actions(jnp.asarray(observation, jnp.float32),
                                                     jax.random.fold_in(action_key, done)))
            t_env = time.time()
            next_observation, reward, terminated, truncated, info = env.step(action)
            env_time += time.time() - t_env
            reward = online_reward(task, float(reward))
            buffer.add({"observations": observation, "actions": action, "rewards": reward,
                        "masks": 1.0 - float(terminated), "next_observations": next_observation})
            episode.actions.append(action)
            episode.total += reward
            done += 1
            step = offline_steps + done
            if terminated or truncated:
                write("episodes", step, {"success": float(info.get("success", 0.0)), "return": episode.total,
                                         "episode_length": len(episode.actions), "episode": episode.index})
                episode = _Episode(episode.index + 1)
                observation = _restart_episode(env, episode, buffer)
            else:
                observation = next_observation
            batch_rng = np.random.default_rng([config.seed, done])
            batch = {k: jnp.asarray(v) for k, v in buffer.sample(rows_per_update, batch_rng, balanced).items()}
            agent, update_info = agent.update(batch)
            window.pending.append(update_info)
            loop_time += time.time() - t0
            steps_this_process += 1
            bar.update(1)

            if done % config.log_interval == 0 or done == online_steps:
                metrics = window.mean()
                if not all(np.isfinite(v) for v in metrics.values()):
                    raise FloatingPointError(f"online training diverged by step {step}: non-finite metrics "
                                             f"{ {k: v for k, v in metrics.items() if not np.isfinite(v)} }; the last "
                                             f"good checkpoint is in {checkpoint_dir}")
                rate = steps_this_process / max(loop_time, 1e-9)
                write("online", step, {**metrics, "online_step": done, "steps_per_s": rate,
                                       "env_time_share": env_time / max(loop_time, 1e-9),
                                       "buffer_rows": len(buffer), "online_rows": buffer.online_size})
                window = _Window()
                bar.set_postfix({"steps_per_s": f"{rate:.1f}"}, refresh=False)
            if config.eval_episodes and (done % config.eval_interval == 0 or done == online_steps):
                evaluate_at(step)
                bar.set_postfix({"success": f"{evals[-1]['success']:.2f}"}, refresh=True)
            if done % config.checkpoint_interval == 0 or done == online_steps:
                window.settle()
                _save(replay_dir, checkpoint_dir, buffer, agent, step, done, offline_steps, offline_fingerprint,
                      episode, window)

    offline_evals = [e for e in evals if e["step"] <= offline_steps]
    online_evals = [e for e in evals if e["step"] > offline_steps]
    episodes = [row for row in read_jsonl(run_dir / "episodes.jsonl") if row["step"] > offline_steps]
    return agent, {
        "offline_steps": offline_steps,
        "online_steps": online_steps,
        "online_steps_per_s": steps_this_process / loop_time if steps_this_process else None,
        "online_compile_time_s": compile_time,
        "online_env_time_share": env_time / loop_time if steps_this_process else None,
        "offline_score": task_score(task, offline_evals) if offline_evals else None,
        "online_score": task_score(task, online_evals) if online_evals else None,
        "online_episodes": len(episodes),
        "online_episode_success": float(np.mean([r["success"] for r in episodes])) if episodes else None,
        "replay": {"offline_rows": buffer.offline_size, "online_rows": buffer.online_size,
                   "online_capacity": buffer.online_capacity,
                   "online_evicted": buffer.online_added - buffer.online_size, "sampling": sampling,
                   "rows_per_update": rows_per_update},
    }


def _restart_episode(env, episode: _Episode, buffer: ReplayBuffer) -> np.ndarray:
    """Reset to the episode's seed and replay its actions so far; the observation it is at."""
    observation, _ = env.reset(seed=episode.seed)
    for action in episode.actions:
        observation, *_ = env.step(action)
    if episode.actions:
        stored = buffer.online_rows(buffer.online_added - 1, buffer.online_added)["next_observations"][0]
        if not np.array_equal(np.asarray(observation, stored.dtype), stored):
            warnings.warn("replaying the running episode did not reproduce the checkpointed observation (another "
                          "MuJoCo build?); the online phase continues from the replayed state", RuntimeWarning)
    return observation


def _save(replay_dir: Path, checkpoint_dir: Path, buffer: ReplayBuffer, agent, step: int, done: int,
          offline_steps: int, offline_fingerprint: str, episode: _Episode, window: _Window) -> None:
    """Replay chunk, then state, then the agent: a checkpoint exists only once all three do."""
    saved = max((end for _, end, _ in chunk_ranges(replay_dir)), default=0)
    save_online_chunk(replay_dir, buffer, saved)
    action_dim = buffer.online["actions"].shape[-1]
    save_state(_state_path(replay_dir, step), {
        "offline_steps": np.asarray(offline_steps), "online_added": np.asarray(buffer.online_added),
        "online_done": np.asarray(done), "offline_fingerprint": np.asarray(offline_fingerprint),
        "episode_index": np.asarray(episode.index), "episode_return": np.asarray(episode.total),
        "episode_actions": np.asarray(episode.actions, np.float32).reshape(-1, action_dim),
        "window_keys": np.asarray(sorted(window.sums), dtype=str),
        "window_sums": np.asarray([window.sums[k] for k in sorted(window.sums)], np.float64),
        "window_count": np.asarray(window.count),
    })
    save_checkpoint(checkpoint_dir, step, agent)
    for old in sorted(replay_dir.glob("state-*.npz"))[:-STATES_TO_KEEP]:
        old.unlink()
