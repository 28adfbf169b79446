"""OGBench single-task datasets: name parsing, finding or fetching the files, loading and relabelling.

Loading goes through `ogbench.make_env_and_datasets(task, dataset_path=...)`, so rewards and masks
are relabelled for the task exactly as OGBench does, whether the file was downloaded or generated
here. It is never called without `dataset_path`: without one it would try to download.
"""

from __future__ import annotations

import dataclasses
import difflib
import json
import os
import tempfile
import urllib.error
import urllib.request
from pathlib import Path

import numpy as np

from codrift.data.dataset import Dataset
from codrift.data.files import DatasetFileError, validate_ogbench_file

OGBENCH_URL = "https://rail.eecs.berkeley.edu/datasets/ogbench"
ACTION_CLIP = 1 - 1e-5  # FQL clips dataset actions to keep tanh-policies' targets finite


def default_dataset_dir() -> Path:
    """Where OGBench itself keeps datasets (`~/.ogbench/data`), unless CODRIFT_DATASET_DIR is set."""
    return Path(os.environ.get("CODRIFT_DATASET_DIR", "~/.ogbench/data")).expanduser()


@dataclasses.dataclass(frozen=True)
class OGBenchTask:
    name: str  # cube-single-play-singletask-task2-v0
    dataset: str  # cube-single-play-v0
    env_id: str  # cube-single-singletask-task2-v0

    @property
    def visual(self) -> bool:
        return self.name.startswith("visual-")


def parse_task(name: str) -> OGBenchTask:
    """Split a single-task name into its dataset and environment; unknown names raise with suggestions."""
    import gymnasium
    import ogbench  # noqa: F401  (registers the environments)

    parts = name.split("-")
    if "singletask" not in parts or parts[-1] != "v0" or parts.index("singletask") < 2:
        raise ValueError(
            f"unknown task {name!r}: an OGBench single-task name looks like "
            "'<env>-<dataset type>-singletask[-taskN]-v0', e.g. 'cube-single-play-singletask-task2-v0'"
        )
    pos = parts.index("singletask")
    env_id = "-".join(parts[: pos - 1] + parts[pos:])
    dataset = "-".join(parts[:pos] + ["v0"])
    if env_id not in gymnasium.registry:
        known = [k for k in gymnasium.registry if "singletask" in k]
        close = difflib.get_close_matches(env_id, known, n=3)
        raise ValueError(
            f"unknown task {name!r}: OGBench has no environment {env_id!r}"
            + (f" (did you mean {', '.join(close)}?)" if close else "")
        )
    return OGBenchTask(name=name, dataset=dataset, env_id=env_id)


def dataset_paths(dataset: str, dataset_dir: str | os.PathLike) -> tuple[Path, Path]:
    root = Path(dataset_dir).expanduser()
    return root / f"{dataset}.npz", root / f"{dataset}-val.npz"


def generated_dataset_dir(dataset_dir: str | os.PathLike, dataset: str, episodes: int, seed: int) -> Path:
    """Locally generated data lives apart from official files so the two can never be confused."""
    return Path(dataset_dir).expanduser() / "generated" / f"{dataset}-{episodes}ep-seed{seed}"


def download_dataset(dataset: str, dataset_dir: str | os.PathLike, base_url: str = OGBENCH_URL,
                     timeout: float = 30.0) -> Path:
    """Fetch `<dataset>.npz` and `-val.npz` from `base_url` into `dataset_dir` (atomic renames)."""
    from tqdm.auto import tqdm

    train_path, val_path = dataset_paths(dataset, dataset_dir)
    train_path.parent.mkdir(parents=True, exist_ok=True)
    for path in (val_path, train_path):
        if path.exists():
            continue
        url = f"{base_url.rstrip('/')}/{path.name}"
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".part")
        try:
            with urllib.request.urlopen(url, timeout=timeout) as response, os.fdopen(fd, "wb") as out:
                total = int(response.headers.get("Content-Length") or 0) or None
                with tqdm(total=total, unit="B", unit_scale=True, desc=path.name) as bar:
                    while chunk := response.read(1 << 20):
                        out.write(chunk)
                        bar.update(len(chunk))
            os.replace(tmp, path)
        except (urllib.error.URLError, OSError, ValueError) as error:
            if os.path.exists(tmp):
                os.unlink(tmp)
            raise DatasetFileError(
                f"dataset file {path} is missing and could not be downloaded from {url} ({error}). "
                f"Generate it locally with `codrift data generate {dataset} --out {path.parent}` "
                "(manipulation datasets only) or copy the official file there."
            ) from error
    return train_path


def ensure_dataset(dataset: str, dataset_dir: str | os.PathLike | None = None,
                   generate_episodes: int | None = None, seed: int = 0, base_url: str = OGBENCH_URL) -> Path:
    """Path of a valid training file for `dataset`, generating or downloading it if it is absent.

    With `generate_episodes` the oracle data of that size is used (made on first use, then cached);
    otherwise the official file, downloaded where OGBench keeps it if absent.
    """
    from codrift.data.generate import generate_dataset

    dataset_dir = Path(dataset_dir).expanduser() if dataset_dir else default_dataset_dir()
    if generate_episodes is not None:
        folder = generated_dataset_dir(dataset_dir, dataset, generate_episodes, seed)
        train_path, val_path = dataset_paths(dataset, folder)
        if not (train_path.exists() and val_path.exists()):
            generate_dataset(dataset, folder, num_episodes=generate_episodes, seed=seed)
            meta = {"source": "codrift oracle generation (not an official OGBench file)",
                    "dataset": dataset, "episodes": generate_episodes, "seed": seed}
            (folder / "generation.json").write_text(json.dumps(meta, indent=2))
    else:
        train_path, val_path = dataset_paths(dataset, dataset_dir)
        if not (train_path.exists() and val_path.exists()):
            download_dataset(dataset, dataset_dir, base_url)
    hint = f"Regenerate it with `codrift data generate {dataset}` or delete it to download it again."
    validate_ogbench_file(train_path, hint)
    validate_ogbench_file(val_path, hint)
    return train_path


def make_env(task: str | OGBenchTask, **env_kwargs):
    """The evaluation environment of a single task (no dataset, no network)."""
    import ogbench

    task = parse_task(task) if isinstance(task, str) else task
    return ogbench.make_env_and_datasets(task.name, env_only=True, **env_kwargs)


def load_task(task: str | OGBenchTask, train_path: str | os.PathLike, env=None) -> tuple[object, Dataset, Dataset]:
    """(env, train, val) for a task, from a validated training file and its `-val.npz` sibling.

    Pass `env` (from `make_env`) to relabel with it instead of building a second environment."""
    import ogbench

    task = parse_task(task) if isinstance(task, str) else task
    if env is None:
        env = make_env(task)
    train, val = ogbench.make_env_and_datasets(task.name, dataset_path=str(train_path), dataset_only=True, cur_env=env)
    env_dim = env.observation_space.shape[-1]
    action_dim = env.action_space.shape[-1]
    datasets = []
    for split, arrays in (("train", train), ("val", val)):
        if arrays["observations"].shape[-1] != env_dim or arrays["actions"].shape[-1] != action_dim:
            raise DatasetFileError(
                f"{split} data in {train_path} has observations {arrays['observations'].shape[1:]} and actions "
                f"{arrays['actions'].shape[1:]}, but {task.env_id} has {env_dim} and {action_dim}: "
                "the file belongs to another environment."
            )
        arrays = {k: np.asarray(v) for k, v in arrays.items() if k in Dataset.KEYS}
        arrays["actions"] = np.clip(arrays["actions"], -ACTION_CLIP, ACTION_CLIP)
        datasets.append(Dataset.from_arrays(arrays, source=f"{train_path} ({split})"))
    return env, datasets[0], datasets[1]
