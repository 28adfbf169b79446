"""Evaluation environments of the D4RL tasks.

The original D4RL environments need mujoco-py and MuJoCo 2.1, which no modern stack installs, so
the default is the maintained port in gymnasium-robotics, wrapped where it differs from D4RL:

- AntMaze: observations become D4RL's flat 29-dim layout (`achieved_goal`, the torso x-y, then
  `observation`: qpos[2:] and qvel), the maze has D4RL's fixed start and goal (`ANTMAZE_EVAL_MAPS`),
  and an episode ends when the goal is reached, as in D4RL's evaluation envs
  (`eval=True`). `info['success']` is gymnasium-robotics' goal test (within 0.45; D4RL used 0.5).
- Adroit: the registry's episode length (pen 100, the others 200, as D4RL registers them); pen ends
  when the pen drops (object height < 0.075), as D4RL's pen does; door, hammer and relocate get
  D4RL's sign back on the hand-to-object term of the dense reward (see `AdroitD4RLReward`).

With the `d4rl` package installed, `make_original_env` gives the original environment instead.
"""

from __future__ import annotations

from typing import Any

import gymnasium
import numpy as np

from codrift.tasks import TaskSpec

# Fixed reset (r) and goal (g) cells of the evaluation mazes. Medium and large are the `EVAL_ENV_MAPS`
# of Minari's D4RL AntMaze generation script (Farama-Foundation/minari-dataset-generation-scripts,
# scripts/D4RL/antmaze/create_antmaze_dataset.py), stored as those datasets' eval_env_spec. For umaze
# that script's evaluation map has its wall opening on the other side from the maze the data was
# collected in, so we evaluate in the collection maze of antmaze-umaze instead, whose start and goal
# are D4RL's (start at the bottom-left, goal at the top-left end of the U).
_R, _G = "r", "g"
ANTMAZE_EVAL_MAPS: dict[str, list[list[Any]]] = {
    "umaze": [[1, 1, 1, 1, 1],
              [1, _G, 0, 0, 1],
              [1, 1, 1, 0, 1],
              [1, _R, 0, 0, 1],
              [1, 1, 1, 1, 1]],
    "medium": [[1, 1, 1, 1, 1, 1, 1, 1],
               [1, _R, 0, 1, 1, 0, 0, 1],
               [1, 0, 0, 1, 0, 0, 0, 1],
               [1, 1, 0, 0, 0, 1, 1, 1],
               [1, 0, 0, 1, 0, 0, 0, 1],
               [1, 0, 1, 0, 0, 1, 0, 1],
               [1, 0, 0, 0, 1, 0, _G, 1],
               [1, 1, 1, 1, 1, 1, 1, 1]],
    "large": [[1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1],
              [1, _R, 0, 0, 0, 1, 0, 0, 0, 0, 0, 1],
              [1, 0, 1, 1, 0, 1, 0, 1, 0, 1, 0, 1],
              [1, 0, 0, 0, 0, 0, 0, 1, 0, 0, 0, 1],
              [1, 0, 1, 1, 1, 1, 0, 1, 1, 1, 0, 1],
              [1, 0, 0, 1, 0, 1, 0, 0, 0, 0, 0, 1],
              [1, 1, 0, 1, 0, 1, 0, 1, 0, 1, 1, 1],
              [1, 0, 0, 1, 0, 0, 0, 1, 0, _G, 0, 1],
              [1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1, 1]],
}
ANTMAZE_OBSERVATION_DIM = 29
PEN_DROP_HEIGHT = 0.075  # D4RL's pen ends the episode when the pen falls below this height


class MissingDependencyError(ImportError, ValueError):
    """An optional package a D4RL task needs is not installed (a ValueError too, so the CLI reports it)."""


D4RL_EXTRA_HINT = "install the D4RL extra: pip install 'codrift[d4rl]'"


def require_modules(what: str, modules: tuple[str, ...] = ("gymnasium_robotics", "minari", "h5py")) -> None:
    """Import the D4RL extra's packages, or say in one error which are missing and how to fix it."""
    import importlib

    missing = []
    for module in modules:
        try:
            importlib.import_module(module)
        except ImportError:
            missing.append(module)
    if missing:
        raise MissingDependencyError(f"{what} needs {', '.join(missing)}, which is not installed; {D4RL_EXTRA_HINT}")


def antmaze_flat_observation(observation: dict[str, np.ndarray]) -> np.ndarray:
    """D4RL's 29-dim AntMaze observation (qpos then qvel) from gymnasium-robotics' dict; works on
    a single step or on stacked arrays of an episode."""
    return np.concatenate([observation["achieved_goal"], observation["observation"]], axis=-1).astype(np.float32)


def maze_size(task_name: str) -> str:
    for size in ANTMAZE_EVAL_MAPS:
        if f"-{size}-" in f"-{task_name}-":
            return size
    raise ValueError(f"{task_name!r} names no AntMaze size ({', '.join(ANTMAZE_EVAL_MAPS)})")


class AntMazeD4RLObservation(gymnasium.ObservationWrapper):
    """gymnasium-robotics' dict observation flattened to D4RL's 29-dim layout."""

    def __init__(self, env):
        super().__init__(env)
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, (ANTMAZE_OBSERVATION_DIM,), np.float32)

    def observation(self, observation):
        return antmaze_flat_observation(observation)


class AdroitD4RLReward(gymnasium.Wrapper):
    """D4RL's dense Adroit reward and pen termination on gymnasium-robotics' Adroit v1 envs.

    gymnasium-robotics >= 1.2.1 registers door, hammer and relocate v1 with `+0.1 * |palm - object|`
    where D4RL (and gymnasium-robotics 1.2.0) has `-0.1 * |palm - object|`; the fix is planned as
    AdroitHand*-v2 (Gymnasium-Robotics pull request #220). Subtracting `0.2 * |palm - object|`
    restores D4RL's reward, so returns are comparable with D4RL's reference scores.
    """

    def __init__(self, env, correct_hand_term: bool, terminate_on_drop: bool):
        super().__init__(env)
        self.correct_hand_term = correct_hand_term
        self.terminate_on_drop = terminate_on_drop

    def _hand_to_object_distance(self) -> float:
        inner = self.env.unwrapped
        if hasattr(inner, "handle_site_id"):  # door: palm to the door handle
            target = inner.data.site_xpos[inner.handle_site_id]
            palm = inner.data.site_xpos[inner.grasp_site_id]
        else:  # hammer, relocate: palm to the object body
            target = inner.data.xpos[inner.obj_body_id]
            palm = inner.data.site_xpos[inner.S_grasp_site_id]
        return float(np.linalg.norm(palm.ravel() - target.ravel()))

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        if self.correct_hand_term:
            reward = float(reward) - 0.2 * self._hand_to_object_distance()
        if self.terminate_on_drop:
            inner = self.env.unwrapped
            terminated = terminated or bool(inner.data.xpos[inner.obj_body_id][2] < PEN_DROP_HEIGHT)
        return observation, reward, terminated, truncated, info


def adroit_reward_needs_fix(env_id: str) -> bool:
    """Whether this gymnasium-robotics Adroit env carries the flipped hand-to-object reward sign."""
    import gymnasium_robotics
    from packaging.version import Version

    affected = any(env_id.startswith(f"AdroitHand{name}") for name in ("Door", "Hammer", "Relocate"))
    return affected and env_id.endswith("-v1") and Version(gymnasium_robotics.__version__) >= Version("1.2.1")


def make_gymnasium_robotics_env(task: TaskSpec):
    """The gymnasium-robotics evaluation env of a D4RL registry row (`TaskSpec`), made D4RL-like."""
    require_modules(f"the {task.name} environment", ("gymnasium_robotics",))
    import gymnasium_robotics

    gymnasium.register_envs(gymnasium_robotics)
    if task.suite == "d4rl-antmaze":
        env = gymnasium.make(task.env_id, maze_map=ANTMAZE_EVAL_MAPS[maze_size(task.name)], continuing_task=False,
                             reset_target=False, max_episode_steps=task.episode_length)
        return AntMazeD4RLObservation(env)
    if task.suite == "d4rl-adroit":
        env = gymnasium.make(task.env_id, max_episode_steps=task.episode_length)
        return AdroitD4RLReward(env, correct_hand_term=adroit_reward_needs_fix(task.env_id),
                              terminate_on_drop=task.env_id.startswith("AdroitHandPen"))
    raise ValueError(f"{task.name} is not a D4RL task (suite {task.suite!r})")


def make_original_env(task: TaskSpec):
    """The original D4RL environment of `task` (needs the `d4rl` package), with gymnasium's API."""
    try:
        import d4rl  # noqa: F401  (registers the environments with gym)
        import gym
    except ImportError as error:
        raise MissingDependencyError(
            f"{task.name}: training on an original D4RL file evaluates in the original environment "
            f"{task.d4rl_name}, which needs the `d4rl` package (with mujoco-py and the MuJoCo 2.1 binary), "
            f"and it is not importable ({error}). Use the Minari dataset {task.dataset} instead (leave "
            "--dataset-dir unset or point it at a Minari datasets folder), which evaluates in gymnasium-robotics."
        ) from error
    return LegacyGymEnv(gym.make(task.d4rl_name), antmaze=task.suite == "d4rl-antmaze")


class LegacyGymEnv:
    """gymnasium's reset/step API over a gym < 0.26 env (what `d4rl` builds), with `info['success']`:
    AntMaze's sparse reward (the eval env ends the episode at the goal) or Adroit's `goal_achieved`."""

    def __init__(self, env, antmaze: bool):
        self.env, self.antmaze = env, antmaze
        self.observation_space = gymnasium.spaces.Box(-np.inf, np.inf, env.observation_space.shape, np.float32)
        space = env.action_space
        self.action_space = gymnasium.spaces.Box(space.low.astype(np.float32), space.high.astype(np.float32))

    def reset(self, seed: int | None = None, options=None):
        if seed is not None:
            self.env.seed(seed)
        return np.asarray(self.env.reset(), np.float32), {"success": False}

    def step(self, action):
        observation, reward, done, info = self.env.step(np.asarray(action))
        truncated = bool(info.get("TimeLimit.truncated", False))
        success = reward > 0 if self.antmaze else bool(info.get("goal_achieved", False))
        info = {**info, "success": bool(success)}
        return np.asarray(observation, np.float32), float(reward), bool(done) and not truncated, truncated, info

    def close(self) -> None:
        self.env.close()
