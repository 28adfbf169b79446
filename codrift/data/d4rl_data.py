"""D4RL datasets: Minari's maintained copies (default) or the original D4RL hdf5 files.

Where the data comes from follows `dataset_dir`:

- unset, or a folder without `<d4rl_name>.hdf5`: the Minari dataset of the task (`task.dataset`, e.g.
  `D4RL/pen/human-v2`), read from that folder as a Minari datasets root (default: Minari's own,
  `$MINARI_DATASETS_PATH` or `~/.minari/datasets`). A missing dataset is downloaded by Minari
  when a network is reachable; otherwise the error says where to put it. Evaluation runs in
  gymnasium-robotics (`codrift.envs.d4rl_envs`).
- an original D4RL `.hdf5` file, or a folder holding `<d4rl_name>.hdf5` (e.g. `pen-human-v1.hdf5`):
  that file, in D4RL's flat format. Evaluation then needs the original environment (`d4rl`).

Labels follow FQL's D4RL loader: AntMaze rewards are `r - 1`, masks `1 - terminal`; Adroit rewards
are kept, masks `1 - terminal`. Dataset actions are clipped to +-(1 - 1e-5) as for OGBench. The last
5% of the episodes (at least one) are held out as the validation set.
"""

from __future__ import annotations

import contextlib
import os
import socket
from pathlib import Path
from typing import Iterator

import numpy as np

from codrift.data.dataset import Dataset
from codrift.data.files import DatasetFileError
from codrift.data.ogbench_data import ACTION_CLIP
from codrift.envs.d4rl_envs import (
    ANTMAZE_EVAL_MAPS,
    antmaze_flat_observation,
    make_gymnasium_robotics_env,
    make_original_env,
    maze_size,
    require_modules,
)
from codrift.tasks import TaskSpec

VAL_FRACTION = 0.05
D4RL_KEYS = ("observations", "actions", "rewards", "terminals", "timeouts")
MINARI_HOST = "huggingface.co"  # Minari >= 0.5 serves its datasets from the Hugging Face hub


def minari_root(dataset_dir: str | os.PathLike | None = None) -> Path:
    """The Minari datasets folder: `dataset_dir`, else Minari's default (`$MINARI_DATASETS_PATH`
    or `~/.minari/datasets`)."""
    if dataset_dir is not None:
        root = Path(dataset_dir).expanduser()
        if root.is_file():
            raise ValueError(f"{root} is a file; for a D4RL task --dataset-dir is a Minari datasets folder or an "
                             "original D4RL .hdf5 file")
        return root
    return Path(os.environ.get("MINARI_DATASETS_PATH", "~/.minari/datasets")).expanduser()


def original_file(task: TaskSpec, dataset_dir: str | os.PathLike | None) -> Path | None:
    """The original D4RL file `dataset_dir` selects: the file itself, or `<d4rl_name>.hdf5` inside it."""
    if dataset_dir is None:
        return None
    path = Path(dataset_dir).expanduser()
    if path.suffix in (".hdf5", ".h5"):
        if not path.is_file():
            raise FileNotFoundError(f"D4RL file {path} does not exist")
        return path
    candidate = path / f"{task.d4rl_name}.hdf5"
    return candidate if candidate.is_file() else None


def make_env(task: TaskSpec, dataset_dir: str | os.PathLike | None = None):
    """The evaluation env: original D4RL for an original file, gymnasium-robotics otherwise."""
    if original_file(task, dataset_dir) is not None:
        return make_original_env(task)
    return make_gymnasium_robotics_env(task)


# --- Minari -------------------------------------------------------------------------------------

@contextlib.contextmanager
def _minari_root_env(root: Path) -> Iterator[None]:
    """Minari's download writes below $MINARI_DATASETS_PATH; point it at `root` for the call."""
    previous = os.environ.get("MINARI_DATASETS_PATH")
    os.environ["MINARI_DATASETS_PATH"] = str(root)
    try:
        yield
    finally:
        if previous is None:
            os.environ.pop("MINARI_DATASETS_PATH", None)
        else:
            os.environ["MINARI_DATASETS_PATH"] = previous


def _network_reachable(host: str = MINARI_HOST) -> bool:
    if os.environ.get("HF_HUB_OFFLINE", "0").lower() not in ("0", "", "false"):
        return False  # the user asked the Hugging Face client to stay offline
    try:
        socket.getaddrinfo(host, 443)
    except OSError:
        return False
    return True


def _missing_minari_message(dataset_id: str, root: Path, reason: str) -> str:
    return (
        f"Minari dataset {dataset_id} is not in {root} ({reason}). On a machine with a network run "
        f"`MINARI_DATASETS_PATH={root} minari download {dataset_id}` (or `minari download {dataset_id}` and copy "
        f"~/.minari/datasets/{dataset_id} to {root / dataset_id}); the folder must hold data/main_data.hdf5 and "
        "data/metadata.json. Or pass --dataset-dir pointing at an original D4RL .hdf5 file."
    )


def ensure_minari_dataset(dataset_id: str, root: Path):
    """The local `MinariDataset`, downloaded into `root` first when it is absent and a network exists."""
    require_modules(f"the Minari dataset {dataset_id}")
    import minari

    data_path = root / dataset_id / "data"
    if not (data_path / "metadata.json").is_file():
        if not _network_reachable():
            raise FileNotFoundError(_missing_minari_message(dataset_id, root, "no network to download it"))
        try:
            with _minari_root_env(root):
                minari.download_dataset(dataset_id)
        except Exception as error:  # network, hub and version errors all end the same way for the user
            raise FileNotFoundError(_missing_minari_message(dataset_id, root, f"download failed: {error}")) from error
    try:
        return minari.MinariDataset(str(data_path))
    except Exception as error:
        raise DatasetFileError(
            f"{data_path} is not a readable Minari dataset ({type(error).__name__}: {error}); delete "
            f"{root / dataset_id} and download it again with `minari download {dataset_id}`"
        ) from error


def _walls(maze_map) -> list[list[bool]]:
    return [[cell == 1 for cell in row] for row in maze_map]


def check_maze(task: TaskSpec, dataset) -> None:
    """Refuse a Minari AntMaze dataset collected in another maze than the one we evaluate in."""
    spec = dataset.spec.env_spec
    maze = None if spec is None else spec.kwargs.get("maze_map")
    ours = ANTMAZE_EVAL_MAPS[maze_size(task.name)]
    if maze is not None and _walls(maze) != _walls(ours):
        raise DatasetFileError(
            f"the Minari dataset {task.dataset} was collected in the maze {maze}, but {task.name} is evaluated "
            f"in {ours}: the walls differ, so the data belongs to another maze"
        )


def read_minari_episodes(task: TaskSpec, dataset) -> list[dict[str, np.ndarray]]:
    """Episodes as flat arrays: observations (T+1 rows), actions, rewards, terminals (T rows)."""
    episodes = []
    for episode in dataset.iterate_episodes():
        observations = episode.observations
        if task.suite == "d4rl-antmaze":
            if not isinstance(observations, dict) or not {"achieved_goal", "observation"} <= set(observations):
                raise DatasetFileError(
                    f"{task.dataset}: AntMaze observations must be dicts with 'achieved_goal' and 'observation', "
                    f"got {type(observations).__name__}"
                    + (f" with keys {sorted(observations)}" if isinstance(observations, dict) else "")
                )
            observations = antmaze_flat_observation(observations)
        rewards = np.asarray(episode.rewards, np.float32)
        terminals = np.asarray(episode.terminations, bool)
        if task.suite == "d4rl-antmaze":
            # Minari collected AntMaze as a continuing task, so it never sets terminations; D4RL's files mark
            # every step at the goal terminal (terminal == sparse reward, D4RL issue #199), and FQL's
            # masks come from those terminals. Goal steps are therefore the terminals here too.
            terminals = terminals | (rewards > 0)
        episodes.append({"observations": np.asarray(observations, np.float32),
                         "actions": np.asarray(episode.actions, np.float32),
                         "rewards": rewards, "terminals": terminals})
    return episodes


# --- original D4RL files -------------------------------------------------------------------------

def read_d4rl_file(path: str | os.PathLike) -> list[dict[str, np.ndarray]]:
    """Episodes of an original D4RL hdf5 file (flat arrays, episodes end at terminals or timeouts).

    With `next_observations` in the file every row is a transition; without it the next observation
    is the next row, so each episode's last row is dropped unless it is terminal (its next state is
    never used), as `d4rl.qlearning_dataset` does."""
    require_modules(f"reading {path}", ("h5py",))
    import h5py

    path = Path(path)
    try:
        with h5py.File(path, "r") as file:
            missing = [k for k in D4RL_KEYS if k not in file]
            if missing:
                raise DatasetFileError(
                    f"D4RL file {path} lacks {missing}; an original D4RL file holds {list(D4RL_KEYS)} "
                    "(and optionally next_observations) as flat arrays"
                )
            arrays = {k: np.asarray(file[k]) for k in (*D4RL_KEYS, "next_observations") if k in file}
    except DatasetFileError:
        raise
    except OSError as error:
        raise DatasetFileError(f"D4RL file {path} is truncated or not an hdf5 file ({error})") from error

    n = len(arrays["observations"])
    expected_ndim = {"observations": 2, "actions": 2, "next_observations": 2,
                     "rewards": 1, "terminals": 1, "timeouts": 1}
    for key, value in arrays.items():
        if value.ndim != expected_ndim[key] or len(value) != n:
            raise DatasetFileError(
                f"D4RL file {path}: '{key}' has shape {value.shape}; expected {expected_ndim[key]} dimension(s) "
                f"with {n} rows like 'observations'"
            )
        if np.issubdtype(value.dtype, np.floating) and not np.all(np.isfinite(value)):
            bad = int(np.argmax(~np.isfinite(value).reshape(n, -1).all(-1)))
            raise DatasetFileError(f"D4RL file {path}: '{key}' contains NaN or inf (first at row {bad})")
    if n == 0:
        raise DatasetFileError(f"D4RL file {path} holds no transitions")
    if "next_observations" in arrays and arrays["next_observations"].shape != arrays["observations"].shape:
        raise DatasetFileError(f"D4RL file {path}: next_observations and observations differ in shape")

    terminals, timeouts = arrays["terminals"].astype(bool), arrays["timeouts"].astype(bool)
    ends = terminals | timeouts
    starts = np.flatnonzero(np.concatenate([[True], ends[:-1]]))
    stops = np.append(starts[1:], n)  # the last episode may be unfinished; its last row is then dropped
    episodes = []
    for start, stop in zip(starts, stops):
        rows = np.arange(start, stop)
        if "next_observations" in arrays:
            next_observations = arrays["next_observations"][rows]
        else:
            keep = terminals[rows] | (rows + 1 < stop)  # the next row is this episode's, or it does not matter
            rows = rows[keep]
            next_observations = arrays["observations"][np.minimum(rows + 1, n - 1)]
        if len(rows):
            episodes.append({"observations": arrays["observations"][rows].astype(np.float32),
                             "next_observations": next_observations.astype(np.float32),
                             "actions": arrays["actions"][rows].astype(np.float32),
                             "rewards": arrays["rewards"][rows].astype(np.float32),
                             "terminals": terminals[rows]})
    return episodes


# --- shared ---------------------------------------------------------------------------------------

def split_episodes(episodes: list, source: str) -> tuple[list, list]:
    """All but the last 5% of the episodes (at least one) for training, those for validation."""
    if len(episodes) < 2:
        raise DatasetFileError(f"{source} holds {len(episodes)} episode(s); a train and a validation split need 2")
    num_val = max(1, int(round(VAL_FRACTION * len(episodes))))
    return episodes[:-num_val], episodes[-num_val:]


def to_dataset(task: TaskSpec, episodes: list[dict[str, np.ndarray]], source: str) -> Dataset:
    """Transitions with FQL's D4RL labels from episodes (observations with one more row than
    actions, or explicit next_observations)."""
    parts: dict[str, list[np.ndarray]] = {k: [] for k in Dataset.KEYS}
    for episode in episodes:
        observations = episode["observations"]
        if "next_observations" in episode:
            current, following = observations, episode["next_observations"]
        else:
            current, following = observations[:-1], observations[1:]
        rewards = episode["rewards"] - 1.0 if task.suite == "d4rl-antmaze" else episode["rewards"]
        parts["observations"].append(current)
        parts["next_observations"].append(following)
        parts["actions"].append(np.clip(episode["actions"], -ACTION_CLIP, ACTION_CLIP))
        parts["rewards"].append(rewards.astype(np.float32))
        parts["masks"].append(1.0 - episode["terminals"].astype(np.float32))
    arrays = {k: np.concatenate(v) for k, v in parts.items()}
    return Dataset.from_arrays(arrays, source=source)


def _check_dims(task: TaskSpec, env, data: Dataset, source: str) -> None:
    env_dim, action_dim = env.observation_space.shape[-1], env.action_space.shape[-1]
    if data.observation_dim != env_dim or data.action_dim != action_dim:
        raise DatasetFileError(
            f"{source} has observations of dimension {data.observation_dim} and actions of {data.action_dim}, but "
            f"{task.name}'s environment has {env_dim} and {action_dim}: the data belongs to another task"
        )


def load_d4rl(task: TaskSpec, dataset_dir: str | os.PathLike | None = None,
              env=None) -> tuple[object, Dataset, Dataset, Path]:
    """(env, train, val, dataset path) of a D4RL registry row (`TaskSpec`)."""
    path = original_file(task, dataset_dir)
    if path is not None:
        if env is None:
            env = make_original_env(task)
        episodes, source = read_d4rl_file(path), str(path)
    else:
        if env is None:
            env = make_gymnasium_robotics_env(task)
        root = minari_root(dataset_dir)
        dataset = ensure_minari_dataset(task.dataset, root)
        if task.suite == "d4rl-antmaze":
            check_maze(task, dataset)
        path, source = root / task.dataset, f"Minari dataset {task.dataset} in {root}"
        episodes = read_minari_episodes(task, dataset)
        for episode in episodes:
            if len(episode["observations"]) != len(episode["actions"]) + 1:
                raise DatasetFileError(
                    f"{source}: an episode has {len(episode['observations'])} observations for "
                    f"{len(episode['actions'])} actions; Minari stores one more observation than actions"
                )
    train_episodes, val_episodes = split_episodes(episodes, source)
    train = to_dataset(task, train_episodes, f"{source} (train)")
    val = to_dataset(task, val_episodes, f"{source} (val)")
    _check_dims(task, env, train, source)
    return env, train, val, path
