"""The offline training loop: `train(config) -> run directory`.

A run directory holds `config.json` (the resolved config), `train.jsonl/csv`, `eval.jsonl/csv`,
`tensorboard/`, `checkpoints/` (Orbax) and `summary.json` with the protocol score. Gradient
steps run in jit-compiled chunks (`lax.scan` over updates, batches sampled on the device), so the
host only wakes up to log, evaluate and checkpoint.
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

from codrift.agents import get_agent
from codrift.checkpoints import latest_step, restore_checkpoint, save_checkpoint
from codrift.config import TrainConfig
from codrift.data.dataset import Dataset, gather_transitions
from codrift.data.sources import load_benchmark, make_eval_env
from codrift.evaluation import evaluate, make_policy, task_score
from codrift.online import check_resumable, resolve_schedule, run_online_phase
from codrift.pixels import make_random_crop
from codrift.records import MetricsLog, read_jsonl, write_json_atomic
from codrift.tasks import TaskSpec, get_task, resolve_agent_config

MAX_CHUNK = 1000


def run_dir_of(config: TrainConfig) -> Path:
    setting = "" if config.setting == "offline" else "-online"  # a task may be registered in both settings
    name = config.run_name or f"{config.task}/{config.agent_name}{setting}-seed{config.seed}"
    return Path(config.output_dir).expanduser() / name


def _chunk_length(config: TrainConfig) -> int:
    length = math.gcd(config.steps, config.log_interval, config.eval_interval, config.checkpoint_interval)
    while length > MAX_CHUNK:
        length = next(d for d in range(MAX_CHUNK, 0, -1) if length % d == 0)
    return length


def make_update_chunk(batch_size: int, length: int, frame_stack: int = 1, augment: Callable | None = None):
    """jit(agent, data, key) -> (agent, mean metrics) running `length` updates on uniform batches.

    `frame_stack` > 1 stacks frames as each batch is drawn (`data` then holds `episode_starts`);
    `augment(batch, key) -> batch` (pixel tasks: `codrift.pixels.make_random_crop`) runs on each batch."""

    @jax.jit
    def chunk(agent, data: dict[str, jax.Array], key: jax.Array):
        size = data["observations"].shape[0]

        def body(agent, step_key):
            idx = jax.random.randint(step_key, (batch_size,), 0, size)
            batch = gather_transitions(data, idx, frame_stack)
            if augment is not None:
                batch = augment(batch, jax.random.fold_in(step_key, 1))
            return agent.update(batch)

        agent, infos = jax.lax.scan(body, agent, jax.random.split(key, length))
        return agent, jax.tree_util.tree_map(jnp.mean, infos)

    return chunk


def resolved_config(config: TrainConfig, task: TaskSpec, agent, dataset_path: Path, data: Dataset) -> dict[str, Any]:
    import flax
    import ogbench

    return {
        "train": config.to_dict(),
        "task": dataclasses.asdict(task),
        "agent_name": config.agent_name,
        "agent": dataclasses.asdict(agent.config),
        "dataset_path": str(dataset_path),
        "dataset_transitions": len(data),
        "observation_dim": data.observation_dim,
        "observation_shape": list(data.observation_shape),
        "action_dim": data.action_dim,
        "versions": {"jax": jax.__version__, "flax": flax.__version__, "ogbench": getattr(ogbench, "__version__", "?")},
    }


# Settings that may differ between a run and its resumption.
RESUMABLE_CHANGES = ("steps", "online_steps", "progress", "eval_episodes", "eval_interval", "log_interval",
                     "checkpoint_interval")


def _check_resumable(run_dir: Path, resolved: dict[str, Any]) -> None:
    """Refuse to continue a run directory whose checkpoints come from a different configuration."""
    import json

    path = run_dir / "config.json"
    if not path.exists() or latest_step(run_dir / "checkpoints") is None:
        return
    old = json.loads(path.read_text())
    new = json.loads(json.dumps(resolved))  # same list/tuple normalisation as the saved file
    differences = sorted(k for k in set(old["agent"]) | set(new["agent"]) if old["agent"].get(k) != new["agent"].get(k))
    differences += sorted(f"train.{k}" for k in set(old["train"]) | set(new["train"])
                          if k not in RESUMABLE_CHANGES and old["train"].get(k) != new["train"].get(k))
    if differences:
        raise ValueError(
            f"{run_dir} already holds checkpoints of a run with other settings ({', '.join(differences)}); "
            "pass another --run-name or --output-dir, or delete that directory to start over"
        )


def train(config: TrainConfig) -> Path:
    from tqdm.auto import tqdm

    task = get_task(config.task, config.setting)
    agent_cls = get_agent(config.agent_name)
    config = resolve_schedule(config, task, agent_cls)
    env = make_eval_env(task, config.dataset_dir)
    # Resolved before any dataset is generated or downloaded, so bad agent options fail at once.
    agent_config = resolve_agent_config(agent_cls, task, env.action_space.shape[-1], config.agent)
    loaded = load_benchmark(task, config.dataset_dir, config.dataset_episodes, config.dataset_seed, env)
    env, train_data, val_data, dataset_path = loaded.env, loaded.train, loaded.val, loaded.dataset_path
    if getattr(agent_cls, "needs_next_actions", False):
        train_data, val_data = train_data.with_next_actions(), val_data.with_next_actions()
    agent = agent_cls.create(config.seed, train_data.observation_shape, train_data.action_dim, agent_config)
    run_dir = run_dir_of(config)
    run_dir.mkdir(parents=True, exist_ok=True)
    resolved = resolved_config(config, task, agent, dataset_path, train_data)
    _check_resumable(run_dir, resolved)
    write_json_atomic(run_dir / "config.json", resolved)

    checkpoint_dir = run_dir / "checkpoints"
    start = 0
    if latest_step(checkpoint_dir) is not None:
        agent, start = restore_checkpoint(checkpoint_dir, agent)
    check_resumable(run_dir, config, start)
    evals = [row for row in read_jsonl(run_dir / "eval.jsonl") if row["step"] <= start]

    log = MetricsLog(run_dir)
    if start < config.steps:  # (the online phase keeps and reuses its own rows past the checkpoint)
        for stream in ("train", "val", "eval"):
            log.drop_after(stream, start)
    length = _chunk_length(config)
    val_rng = np.random.default_rng(config.seed + 1)
    key = jax.random.fold_in(jax.random.PRNGKey(config.seed), start)
    compile_start = time.time()
    if start < config.steps:  # nothing to compile (or copy to the device) once the offline phase is done
        data = {k: jnp.asarray(v) for k, v in train_data.arrays.items()}
        # Compiled ahead of the loop so that steps/s measures training, not XLA compilation.
        augment = make_random_crop() if task.visual else None
        chunk = make_update_chunk(agent.config.batch_size, length, train_data.frame_stack, augment)
        chunk = chunk.lower(agent, data, key).compile()
    compile_time = time.time() - compile_start
    wall_start, trained_time, step = time.time(), 0.0, start
    postfix: dict[str, str] = {}
    with tqdm(total=config.steps, initial=start, desc=task.name, unit="step", disable=not config.progress) as bar:
        while step < config.steps:
            key, chunk_key = jax.random.split(key)
            t0 = time.time()
            agent, info = chunk(agent, data, chunk_key)
            info = jax.device_get(info)
            trained_time += time.time() - t0
            step += length
            bar.update(length)
            if not all(np.isfinite(v) for v in info.values()):
                raise FloatingPointError(
                    f"training diverged by step {step}: non-finite metrics "
                    f"{ {k: float(v) for k, v in info.items() if not np.isfinite(v)} }. The last good "
                    f"checkpoint is in {checkpoint_dir}; lower alpha or the learning rate, or set normalize_value."
                )
            if step % config.log_interval == 0 or step == config.steps:
                steps_per_s = (step - start) / max(trained_time, 1e-9)
                log.write("train", step, {**info, "steps_per_s": steps_per_s})
                val_batch = {k: jnp.asarray(v) for k, v in val_data.sample(agent.config.batch_size, val_rng).items()}
                val_info = jax.device_get(agent.validation_metrics(val_batch, jax.random.PRNGKey(step)))
                log.write("val", step, val_info)
                postfix["steps_per_s"] = f"{steps_per_s:.1f}"
                bar.set_postfix(postfix, refresh=False)
            if config.eval_episodes and (step % config.eval_interval == 0 or step == config.steps):
                result = evaluate(make_policy(agent, config.seed + step), env, config.eval_episodes, seed=config.seed,
                                  task=task)
                log.write("eval", step, result)
                evals.append({"step": step, **result})
                postfix["success"] = f"{result['success']:.2f}"
                bar.set_postfix(postfix, refresh=True)
            if step % config.checkpoint_interval == 0 or step == config.steps:
                save_checkpoint(checkpoint_dir, step, agent)
    online_summary: dict[str, Any] = {}
    if config.online_steps:
        data = chunk = None  # the offline arrays' device copy is not needed online
        agent, online_summary = run_online_phase(config, task, agent, env, train_data, run_dir, log, evals, step)
    log.close()

    summary = {
        "task": task.name,
        "agent": config.agent_name,
        "seed": config.seed,
        "steps": config.steps,
        "wall_time_s": time.time() - wall_start,
        "compile_time_s": compile_time,
        "update_steps_per_s": (config.steps - start) / max(trained_time, 1e-9) if config.steps > start else None,
        "evaluations": evals,
        "final_success": evals[-1]["success"] if evals else None,
        "score": task_score(task, evals) if evals else None,
        "score_protocol": task.score_protocol,
        "run_dir": str(run_dir),
        **online_summary,
    }
    if online_summary.get("online_score") is not None:
        summary["score"] = online_summary["online_score"]  # the paper's offline-to-online column
    write_json_atomic(run_dir / "summary.json", summary)
    return run_dir


def load_run(run_dir: str | Path, step: int | None = None):
    """(agent, step, resolved config) restored from a run directory's checkpoint."""
    import json

    run_dir = Path(run_dir)
    config_path = run_dir / "config.json"
    if not config_path.exists():
        raise FileNotFoundError(f"{run_dir} is not a codrift run directory (no config.json)")
    resolved = json.loads(config_path.read_text())
    agent_values = {k: tuple(v) if isinstance(v, list) else v for k, v in resolved["agent"].items()}
    agent_cls = get_agent(resolved["agent_name"])
    template = agent_cls.create(resolved["train"]["seed"], tuple(resolved["observation_shape"]),
                                resolved["action_dim"], agent_cls.config_class(**agent_values))
    agent, step = restore_checkpoint(run_dir / "checkpoints", template, step)
    return agent, step, resolved
