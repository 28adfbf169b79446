"""Generate OGBench manipulation datasets locally with the scripted oracles `ogbench` ships.

The settings follow OGBench's official `data_gen_scripts` (see `shared/notes/benchmark-facts.md`):
the environment runs in `data_collection` mode without goal termination, episodes are 1001
steps, `play` data comes from the plan oracles (plan noise 0.1, smoothing 0.5) and `noisy`
data from the Markov oracles (`min_norm=0.4`, per-episode Gaussian action noise
`xi ~ U(0, 0.1)` scaled x1, x1, x1, x3, x10, random actions with probability 0.1, or 0.2 for
puzzles). The file format is OGBench's: a training `.npz` and a `-val.npz` holding one tenth
as many episodes, trajectories concatenated, `terminals` true on each trajectory's last row.
`visual-` datasets are the same rollouts in the pixel env: the oracles read the privileged state
in `info`, and the stored observations are the env's 64x64x3 uint8 frames (rendering needs a
headless MUJOCO_GL backend, see `codrift/__init__.py`). `generate_dataset` also dispatches the
navigate datasets to `codrift.data.navigate`.
"""

from __future__ import annotations

import os
import time
from pathlib import Path
from typing import Callable

import numpy as np

from codrift.data.files import save_npz_atomic
from codrift.records import write_json_atomic

EPISODE_STEPS = 1001
PLAN_NOISE = 0.1
PLAN_NOISE_SMOOTHING = 0.5
MARKOV_MIN_NORM = 0.4
NOISY_MAX_XI = 0.1
NOISY_DIM_SCALE = np.array([1.0, 1.0, 1.0, 3.0, 10.0])
MANIPULATION_PREFIXES = ("cube-", "scene", "puzzle-")
GENERATION_RECORD = "generation.json"  # written beside locally generated files: how they were made


def parse_manipulation_dataset(dataset_name: str) -> tuple[str, str]:
    """`cube-single-play-v0` -> (`cube-single-v0`, `play`), `visual-scene-noisy-v0` -> (`visual-scene-v0`,
    `noisy`); raises for anything the manipulation oracles cannot generate."""
    parts = dataset_name.split("-")
    if not dataset_name.removeprefix("visual-").startswith(MANIPULATION_PREFIXES):
        raise ValueError(
            f"cannot generate dataset {dataset_name!r} with the manipulation oracles: only cube, scene and puzzle "
            "datasets (state or visual-) have them; pointmaze navigate data has its own oracle "
            "(codrift.data.navigate), other locomotion datasets need OGBench's trained experts "
            "(download them with `ogbench.download_datasets` on a machine with network access)"
        )
    if len(parts) < 3 or parts[-1] != "v0" or parts[-2] not in ("play", "noisy"):
        raise ValueError(
            f"cannot generate dataset {dataset_name!r}: expected '<env>-play-v0' or '<env>-noisy-v0', "
            "e.g. 'cube-single-play-v0'"
        )
    env_name = "-".join(parts[:-2] + ["v0"])
    return env_name, parts[-2]


def _make_oracles(env, env_name: str, dataset_type: str) -> dict:
    from ogbench.manipspace.oracles.markov.button_markov import ButtonMarkovOracle
    from ogbench.manipspace.oracles.markov.cube_markov import CubeMarkovOracle
    from ogbench.manipspace.oracles.markov.drawer_markov import DrawerMarkovOracle
    from ogbench.manipspace.oracles.markov.window_markov import WindowMarkovOracle
    from ogbench.manipspace.oracles.plan.button_plan import ButtonPlanOracle
    from ogbench.manipspace.oracles.plan.cube_plan import CubePlanOracle
    from ogbench.manipspace.oracles.plan.drawer_plan import DrawerPlanOracle
    from ogbench.manipspace.oracles.plan.window_plan import WindowPlanOracle

    if dataset_type == "play":
        plan = dict(env=env, noise=PLAN_NOISE, noise_smoothing=PLAN_NOISE_SMOOTHING)
        cube, button = CubePlanOracle(**plan), ButtonPlanOracle(**plan)
        drawer, window = DrawerPlanOracle(**plan), WindowPlanOracle(**plan)
        puzzle_button = ButtonPlanOracle(gripper_always_closed=True, **plan)
    else:
        markov = dict(env=env, min_norm=MARKOV_MIN_NORM)
        cube, button = CubeMarkovOracle(**markov), ButtonMarkovOracle(**markov)
        drawer, window = DrawerMarkovOracle(**markov), WindowMarkovOracle(**markov)
        puzzle_button = ButtonMarkovOracle(gripper_always_closed=True, **markov)
    env_name = env_name.removeprefix("visual-")
    if env_name.startswith("cube-"):
        return {"cube": cube}
    if env_name.startswith("scene"):
        return {"cube": cube, "button": button, "drawer": drawer, "window": window}
    return {"button": puzzle_button}


def _stack_probability(env_name: str, rng: np.random.Generator) -> float:
    if "single" in env_name:
        return 0.0
    if "double" in env_name:
        return float(rng.uniform(0.0, 0.25))
    if "triple" in env_name:
        return float(rng.uniform(0.05, 0.35))
    if "quadruple" in env_name:
        return float(rng.uniform(0.1, 0.5))
    return 0.5


def _healthy(env_name: str, qpos: np.ndarray) -> bool:
    """OGBench regenerates unhealthy scene episodes. Its exact criterion is not in the notes; ours
    (finite state, the cube never below the table) is our own stand-in for it."""
    if not np.all(np.isfinite(qpos)):
        return False
    if env_name.removeprefix("visual-").startswith("scene"):
        cube_z = qpos[:, 14 + 2]
        return bool(np.all(cube_z > -0.05))
    return True


def make_collection_env(dataset_name: str, episode_steps: int = EPISODE_STEPS):
    """The environment OGBench collects a manipulation dataset in (data-collection mode, no goal
    termination); visual datasets render 64x64 frames, so they need a working MUJOCO_GL backend."""
    import gymnasium
    import ogbench  # noqa: F401  (registers the environments)

    from codrift.pixels import check_rendering

    env_name, _ = parse_manipulation_dataset(dataset_name)
    env = gymnasium.make(env_name, terminate_at_goal=False, mode="data_collection", max_episode_steps=episode_steps)
    if env_name.startswith("visual-"):
        check_rendering(env)
    return env


def generate_episodes(
    dataset_name: str,
    num_episodes: int,
    seed: int = 0,
    episode_steps: int = EPISODE_STEPS,
    progress: Callable[[int], None] | None = None,
    env=None,
) -> dict[str, np.ndarray]:
    """Roll out the oracle for `num_episodes` episodes and return OGBench's flat arrays.

    `env` (from `make_collection_env`) is reused instead of building one; it is left open."""
    env_name, dataset_type = parse_manipulation_dataset(dataset_name)
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    own_env = env is None
    if own_env:
        env = make_collection_env(dataset_name, episode_steps)
    # The oracles draw from numpy's global generator, so it is seeded too.
    np.random.seed(seed)
    rng = np.random.default_rng(seed)
    env.action_space.seed(seed)
    oracles = _make_oracles(env, env_name, dataset_type)
    p_random = (0.2 if env_name.startswith("puzzle") else 0.1) if dataset_type == "noisy" else 0.0

    columns: dict[str, list] = {k: [] for k in ("observations", "actions", "terminals", "qpos", "qvel")}
    has_buttons = env_name.removeprefix("visual-").startswith(("scene", "puzzle"))
    if has_buttons:
        columns["button_states"] = []
    done_episodes = 0
    first_reset = True
    while done_episodes < num_episodes:
        ob, info = env.reset(seed=seed if first_reset else None)
        first_reset = False
        p_stack = _stack_probability(env_name, rng)
        xi = float(rng.uniform(0.0, NOISY_MAX_XI))
        oracle = oracles[info["privileged/target_task"]]
        oracle.reset(ob, info)
        episode: dict[str, list] = {k: [] for k in columns}
        done = False
        while not done:
            if rng.random() < p_random:
                action = env.action_space.sample()
            else:
                action = np.asarray(oracle.select_action(ob, info), dtype=np.float64)
                if dataset_type == "noisy":
                    action = action + rng.normal(0.0, xi * NOISY_DIM_SCALE)
            action = np.clip(action, -1.0, 1.0)
            next_ob, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            if oracle.done:
                oracle_ob, oracle_info = env.unwrapped.set_new_target(p_stack=p_stack)
                oracle = oracles[oracle_info["privileged/target_task"]]
                oracle.reset(oracle_ob, oracle_info)
            episode["observations"].append(ob)
            episode["actions"].append(action)
            episode["terminals"].append(done)
            episode["qpos"].append(info["prev_qpos"])
            episode["qvel"].append(info["prev_qvel"])
            if has_buttons:
                episode["button_states"].append(info["prev_button_states"])
            ob = next_ob
        if not _healthy(env_name, np.asarray(episode["qpos"])):
            continue
        for k, v in episode.items():
            columns[k].extend(v)
        done_episodes += 1
        if progress is not None:
            progress(1)
    if own_env:
        env.close()
    # Visual datasets store frames as uint8 (N, 64, 64, 3), as OGBench's files do.
    dtypes = {"observations": np.uint8 if env_name.startswith("visual-") else np.float32, "actions": np.float32,
              "terminals": bool, "qpos": np.float32, "qvel": np.float32, "button_states": np.int64}
    return {k: np.asarray(v, dtype=dtypes[k]) for k, v in columns.items()}


def generate_dataset(
    dataset_name: str,
    out_dir: str | os.PathLike,
    num_episodes: int = 1000,
    seed: int = 0,
    episode_steps: int = EPISODE_STEPS,
    show_progress: bool = True,
    policy: str | None = None,
) -> Path:
    """Write `<out_dir>/<dataset_name>.npz` and `-val.npz` (num_episodes // 10, at least 1, episodes),
    plus `<dataset_name>.generation.json` recording how they were made and how fast.

    Manipulation datasets (state or visual) use OGBench's oracles; navigate datasets use
    `codrift.data.navigate` (`policy`: "oracle" for pointmaze, the default there; "random" writes
    placeholder files for locomotion pipeline tests). Returns the training file's path. Files are
    written atomically, so an interrupted run never leaves a half-written dataset behind.
    """
    from tqdm.auto import tqdm

    from codrift.data import navigate

    if navigate.is_navigate_dataset(dataset_name):
        policy = policy or "oracle"
        navigate.check_policy(dataset_name, policy)
        env = navigate.make_collection_env(dataset_name, episode_steps)

        def rollout(episodes, episode_seed, progress):
            return navigate.generate_navigate_episodes(dataset_name, episodes, episode_seed, episode_steps, policy,
                                                       progress, env)
    else:
        env_name, dataset_type = parse_manipulation_dataset(dataset_name)
        if policy not in (None, "oracle"):
            raise ValueError(f"{dataset_name} is generated by OGBench's oracles only; got policy={policy!r}")
        policy = f"{'plan' if dataset_type == 'play' else 'markov'} oracle"
        env = make_collection_env(dataset_name, episode_steps)

        def rollout(episodes, episode_seed, progress):
            return generate_episodes(dataset_name, episodes, episode_seed, episode_steps, progress, env)

    out_dir = Path(out_dir).expanduser()
    out_dir.mkdir(parents=True, exist_ok=True)
    num_val = max(1, num_episodes // 10)
    start = time.perf_counter()
    try:
        with tqdm(total=num_episodes + num_val, desc=f"generating {dataset_name}", unit="ep",
                  disable=not show_progress) as bar:
            train = rollout(num_episodes, seed, bar.update)
            # A different seed keeps validation episodes distinct from training ones.
            val = rollout(num_val, seed + 1_000_003, bar.update)
    finally:
        env.close()
    seconds = time.perf_counter() - start
    steps = len(train["actions"]) + len(val["actions"])
    train_path = out_dir / f"{dataset_name}.npz"
    save_npz_atomic(out_dir / f"{dataset_name}-val.npz", val)
    save_npz_atomic(train_path, train)
    placeholder = navigate.PLACEHOLDER_KEY in train
    record = {
        "dataset": dataset_name,
        "source": navigate.PLACEHOLDER_NOTE if placeholder else "codrift local generation with OGBench's recipe "
                                                                   "(not an official OGBench file)",
        "benchmark_data": not placeholder,
        "policy": policy,
        "episodes": num_episodes,
        "validation_episodes": num_val,
        "episode_steps": episode_steps,
        "seed": seed,
        "env_steps": steps,
        "seconds": round(seconds, 2),
        "env_steps_per_s": round(steps / max(seconds, 1e-9), 1),
    }
    write_json_atomic(generation_record_path(train_path), record)
    return train_path


def generation_record_path(train_path: str | os.PathLike) -> Path:
    train_path = Path(train_path)
    return train_path.with_name(train_path.name.removesuffix(".npz") + ".generation.json")
