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
import warnings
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


def generated_dataset_dir(dataset_dir: str | os.PathLike, dataset: str, episodes: int, seed: int,
                          placeholder: bool = False) -> Path:
    """Locally generated data lives apart from official files so the two can never be confused;
    random-policy placeholder data (locomotion pipeline tests) says so in its folder name too."""
    suffix = "-random-policy-placeholder" if placeholder else ""
    return Path(dataset_dir).expanduser() / "generated" / f"{dataset}-{episodes}ep-seed{seed}{suffix}"


def _missing_file_hint(dataset: str, folder: Path) -> str:
    from codrift.data.navigate import needs_expert

    if needs_expert(dataset):
        return (f"Official {dataset} files come from OGBench's servers (`ogbench.download_datasets(['{dataset}'])` "
                f"on a machine with network access; copy both .npz files to {folder}). They cannot be generated "
                "here: OGBench collects them with trained expert policies that codrift cannot obtain.")
    return (f"Generate it locally with `codrift data generate {dataset} --out {folder}` or copy the official "
            "file there.")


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
                + _missing_file_hint(dataset, path.parent)
            ) from error
    return train_path


def ensure_dataset(dataset: str, dataset_dir: str | os.PathLike | None = None,
                   generate_episodes: int | None = None, seed: int = 0, base_url: str = OGBENCH_URL) -> Path:
    """Path of a valid training file for `dataset`, generating or downloading it if it is absent.

    With `generate_episodes` the locally generated data of that size is used (made on first use,
    then cached); otherwise the official file, downloaded where OGBench keeps it if absent.
    Locomotion datasets other than pointmaze cannot be generated (OGBench's experts are needed):
    with `generate_episodes` they are only found if random-policy placeholder files were written
    explicitly beforehand (`codrift data generate <dataset> --policy random`), and a warning says
    that they are not benchmark data. Placeholder files are refused everywhere else.
    """
    from codrift.data.generate import generate_dataset, generation_record_path
    from codrift.data.navigate import PLACEHOLDER_NOTE, needs_expert

    dataset_dir = Path(dataset_dir).expanduser() if dataset_dir else default_dataset_dir()
    placeholder_requested = generate_episodes is not None and needs_expert(dataset)
    if placeholder_requested:
        folder = generated_dataset_dir(dataset_dir, dataset, generate_episodes, seed, placeholder=True)
        train_path, val_path = dataset_paths(dataset, folder)
        if not (train_path.exists() and val_path.exists()):
            raise DatasetFileError(
                f"cannot generate {dataset}: OGBench collects it with trained expert policies, which codrift "
                "cannot obtain; use the official files (drop --dataset-episodes). "
                + _missing_file_hint(dataset, dataset_dir)
                + f" To exercise the pipeline with random-policy placeholder data (NOT benchmark data, scores "
                f"meaningless), write it explicitly first: `codrift data generate {dataset} --policy random "
                f"--episodes {generate_episodes} --seed {seed} --out {folder}`."
            )
        warnings.warn(f"{train_path}: {PLACEHOLDER_NOTE}; scores trained on it mean nothing", stacklevel=2)
    elif generate_episodes is not None:
        folder = generated_dataset_dir(dataset_dir, dataset, generate_episodes, seed)
        train_path, val_path = dataset_paths(dataset, folder)
        if not (train_path.exists() and val_path.exists()):
            generate_dataset(dataset, folder, num_episodes=generate_episodes, seed=seed)
            record = json.loads(generation_record_path(train_path).read_text())
            (folder / "generation.json").write_text(json.dumps(record, indent=2))
    else:
        train_path, val_path = dataset_paths(dataset, dataset_dir)
        if not (train_path.exists() and val_path.exists()):
            download_dataset(dataset, dataset_dir, base_url)
    hint = ("Replace it with the official file from OGBench's servers." if needs_expert(dataset) else
            f"Regenerate it with `codrift data generate {dataset}` or delete it to download it again.")
    for path in (train_path, val_path):
        validate_ogbench_file(path, hint)
        if not placeholder_requested:
            _refuse_placeholder(path)
    return train_path


def _refuse_placeholder(path: Path) -> None:
    from codrift.data.navigate import PLACEHOLDER_KEY

    with np.load(path) as file:
        if PLACEHOLDER_KEY in file.files:
            raise DatasetFileError(
                f"{path} is codrift's random-policy placeholder data ({file[PLACEHOLDER_KEY]}), not the official "
                "OGBench dataset; delete it and put the official file there. Placeholder data is only used where "
                "asked for explicitly (--dataset-episodes after `codrift data generate ... --policy random`)."
            )


def make_env(task: str | OGBenchTask, frame_stack: int = 1, **env_kwargs):
    """The evaluation environment of a single task (no dataset, no network); pixel tasks are checked
    to render, and `frame_stack` > 1 wraps the env in `codrift.pixels.FrameStack`."""
    import ogbench

    from codrift.pixels import FrameStack, check_rendering

    task = parse_task(task) if isinstance(task, str) else task
    env = ogbench.make_env_and_datasets(task.name, env_only=True, **env_kwargs)
    if task.visual:
        check_rendering(env)
    return FrameStack(env, frame_stack) if frame_stack > 1 else env


def load_task(task: str | OGBenchTask, train_path: str | os.PathLike, env=None,
              frame_stack: int = 1) -> tuple[object, Dataset, Dataset]:
    """(env, train, val) for a task, from a validated training file and its `-val.npz` sibling.

    Pass `env` (from `make_env`, or its `FrameStack` wrapper) to relabel with it instead of building
    a second environment. With `frame_stack` > 1 the datasets stack that many frames per observation
    (within trajectories) when sampled, and `env` must deliver stacked observations too."""
    import ogbench

    from codrift.data.dataset import episode_starts

    task = parse_task(task) if isinstance(task, str) else task
    if env is None:
        env = make_env(task, frame_stack=frame_stack)
    train, val = ogbench.make_env_and_datasets(task.name, dataset_path=str(train_path), dataset_only=True, cur_env=env)
    env_shape = tuple(env.observation_space.shape)
    action_dim = env.action_space.shape[-1]
    datasets = []
    for split, arrays in (("train", train), ("val", val)):
        frame_shape = arrays["observations"].shape[1:]
        stacked = (*frame_shape[:-1], frame_shape[-1] * frame_stack)
        if stacked != env_shape or arrays["actions"].shape[-1] != action_dim:
            raise DatasetFileError(
                f"{split} data in {train_path} has observations {frame_shape} (x{frame_stack} stacked: {stacked}) and "
                f"actions {arrays['actions'].shape[1:]}, but {task.env_id} has {env_shape} and {action_dim}: "
                "the file belongs to another environment."
            )
        starts = episode_starts(arrays["terminals"])
        arrays = {k: np.asarray(v) for k, v in arrays.items() if k in Dataset.KEYS}
        arrays["actions"] = np.clip(arrays["actions"], -ACTION_CLIP, ACTION_CLIP)
        if frame_stack > 1:
            arrays["episode_starts"] = starts
        datasets.append(Dataset.from_arrays(arrays, source=f"{train_path} ({split})", frame_stack=frame_stack))
    return env, datasets[0], datasets[1]
