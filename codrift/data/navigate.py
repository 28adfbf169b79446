"""OGBench `navigate` datasets (pointmaze, antmaze, humanoidmaze, antsoccer) generated locally.

OGBench's navigate data (its `data_gen_scripts/generate_locomaze.py`, read, not copied; settings in
`shared/notes/benchmark-facts.md`): the goal-conditioned env with `terminate_at_goal=False` and
1001-step episodes; each episode starts in a uniformly drawn free cell with a goal drawn from the
maze's "vertex" cells (free cells that are not straight corridor pieces); the agent heads for the
BFS subgoal towards the goal, and on reaching the goal a new vertex-cell goal is drawn. Rows hold the
observation, the action, `terminals` (the episode's last row) and the pre-step `qpos`/`qvel`.

- pointmaze: the low-level controller is the subgoal direction itself (a point mass moves where it
  is pushed), plus N(0, 0.5) action noise. This is OGBench's own recipe, so the data is real.
- antmaze, humanoidmaze, antsoccer: OGBench drives the body with trained SAC experts that it
  downloads; codrift cannot obtain them. `policy="random"` writes files in the exact format from a
  uniformly random policy, for testing the pipeline only. Such files carry the `PLACEHOLDER_KEY`
  marker, their record says `benchmark_data: false`, and the loader refuses them as official data.
  (OGBench's antsoccer data comes from a separate script, the agent walking to the ball and then
  dribbling it; placeholders only reproduce its file layout, with a random ball start cell.)
"""

from __future__ import annotations

from typing import Callable

import numpy as np

NAVIGATE_PREFIXES = ("pointmaze-", "antmaze-", "humanoidmaze-", "antsoccer-")
POINTMAZE_NOISE = 0.5
PLACEHOLDER_KEY = "codrift_placeholder"  # 0-d string array inside placeholder .npz files
PLACEHOLDER_NOTE = ("random-policy placeholder written by codrift for pipeline tests; NOT OGBench benchmark data "
                    "(OGBench generates this dataset with trained expert policies)")


def is_navigate_dataset(dataset_name: str) -> bool:
    return dataset_name.startswith(NAVIGATE_PREFIXES) and "-navigate-" in dataset_name


def needs_expert(dataset_name: str) -> bool:
    """True where OGBench's data comes from trained experts that codrift cannot reproduce."""
    return is_navigate_dataset(dataset_name) and not dataset_name.startswith("pointmaze-")


def parse_navigate_dataset(dataset_name: str) -> str:
    """`pointmaze-large-navigate-v0` -> `pointmaze-large-v0`; raises for other datasets."""
    parts = dataset_name.split("-")
    if not is_navigate_dataset(dataset_name) or len(parts) != 4 or parts[-1] != "v0":
        raise ValueError(
            f"cannot generate dataset {dataset_name!r} here: expected '<maze>-<size>-navigate-v0', e.g. "
            "'pointmaze-large-navigate-v0' (stitch, explore and teleport data are not supported)"
        )
    return "-".join(parts[:2] + ["v0"])


def check_policy(dataset_name: str, policy: str) -> None:
    parse_navigate_dataset(dataset_name)
    if policy not in ("oracle", "random"):
        raise ValueError(f"unknown policy {policy!r} for {dataset_name}: choose 'oracle' (pointmaze) or 'random'")
    if policy == "oracle" and needs_expert(dataset_name):
        raise ValueError(
            f"cannot generate {dataset_name}: OGBench collects it with trained SAC expert policies, which codrift "
            "cannot obtain (they are downloaded from OGBench's servers). Download the official files with "
            f"`ogbench.download_datasets(['{dataset_name}'])` on a machine with network access and copy them to "
            "the dataset folder. For pipeline tests only, `--policy random` writes placeholder files in the same "
            "format, marked as not benchmark data."
        )


def _free_and_vertex_cells(maze_map: np.ndarray) -> tuple[list, list]:
    free, vertex = [], []
    for i in range(maze_map.shape[0]):
        for j in range(maze_map.shape[1]):
            if maze_map[i, j] != 0:
                continue
            free.append((i, j))
            vertical_corridor = maze_map[i - 1, j] == 0 and maze_map[i + 1, j] == 0 and \
                maze_map[i, j - 1] == 1 and maze_map[i, j + 1] == 1
            horizontal_corridor = maze_map[i, j - 1] == 0 and maze_map[i, j + 1] == 0 and \
                maze_map[i - 1, j] == 1 and maze_map[i + 1, j] == 1
            if not (vertical_corridor or horizontal_corridor):
                vertex.append((i, j))
    return free, vertex


def make_collection_env(dataset_name: str, episode_steps: int = 1001):
    import gymnasium
    import ogbench  # noqa: F401  (registers the environments)

    return gymnasium.make(parse_navigate_dataset(dataset_name), terminate_at_goal=False,
                          max_episode_steps=episode_steps)


def generate_navigate_episodes(
    dataset_name: str,
    num_episodes: int,
    seed: int = 0,
    episode_steps: int = 1001,
    policy: str = "oracle",
    progress: Callable[[int], None] | None = None,
    env=None,
) -> dict[str, np.ndarray]:
    """Roll out `num_episodes` navigate episodes and return OGBench's flat arrays (plus the
    placeholder marker for `policy="random"`). `env` (from `make_collection_env`) is reused if given."""
    check_policy(dataset_name, policy)
    if num_episodes < 1:
        raise ValueError(f"num_episodes must be >= 1, got {num_episodes}")
    own_env = env is None
    if own_env:
        env = make_collection_env(dataset_name, episode_steps)
    maze = env.unwrapped
    # The env draws goal noise from numpy's global generator, so it is seeded too.
    np.random.seed(seed)
    rng = np.random.default_rng(seed)
    env.action_space.seed(seed)
    free, vertex = _free_and_vertex_cells(maze.maze_map)
    ball = dataset_name.startswith("antsoccer-")

    columns: dict[str, list] = {k: [] for k in ("observations", "actions", "terminals", "qpos", "qvel")}
    for episode in range(num_episodes):
        init_ij, goal_ij = free[rng.integers(len(free))], vertex[rng.integers(len(vertex))]
        task_info = dict(init_ij=init_ij, goal_ij=goal_ij)
        if ball:
            task_info = dict(agent_init_ij=init_ij, ball_init_ij=free[rng.integers(len(free))], goal_ij=goal_ij)
        ob, _ = env.reset(seed=seed if episode == 0 else None, options=dict(task_info=task_info))
        done = False
        while not done:
            if policy == "random":
                action = env.action_space.sample()
            else:
                xy = maze.get_xy()
                subgoal_xy, _ = maze.get_oracle_subgoal(xy, maze.cur_goal_xy)
                direction = subgoal_xy - xy
                action = direction / (np.linalg.norm(direction) + 1e-6) + rng.normal(0.0, POINTMAZE_NOISE, 2)
            action = np.clip(action, -1.0, 1.0)
            next_ob, _, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            if info["success"]:
                maze.set_goal(vertex[rng.integers(len(vertex))])
            columns["observations"].append(ob)
            columns["actions"].append(action)
            columns["terminals"].append(done)
            columns["qpos"].append(info["prev_qpos"])
            columns["qvel"].append(info["prev_qvel"])
            ob = next_ob
        if progress is not None:
            progress(1)
    if own_env:
        env.close()
    dtypes = {"observations": np.float32, "actions": np.float32, "terminals": bool, "qpos": np.float32,
              "qvel": np.float32}
    arrays = {k: np.asarray(v, dtype=dtypes[k]) for k, v in columns.items()}
    if policy == "random":
        arrays[PLACEHOLDER_KEY] = np.array(PLACEHOLDER_NOTE)
    return arrays
