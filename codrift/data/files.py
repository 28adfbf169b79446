"""OGBench dataset files: atomic writing and strict validation before anything trains on them."""

from __future__ import annotations

import os
import tempfile
import zipfile
from pathlib import Path

import numpy as np

REQUIRED_KEYS = ("observations", "actions", "terminals", "qpos", "qvel")
METADATA_PREFIX = "codrift_"  # keys codrift adds to files it writes; OGBench's loader ignores them


class DatasetFileError(ValueError):
    """A dataset file that is missing, unreadable or not in OGBench's format."""


def save_npz_atomic(path: str | os.PathLike, arrays: dict[str, np.ndarray], compress: bool = True) -> None:
    """`np.savez_compressed` (or `np.savez`) to a temporary file in the same folder, synced, then
    renamed over `path`, so a crash leaves either the old file or the new one."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            (np.savez_compressed if compress else np.savez)(f, **arrays)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def validate_ogbench_file(path: str | os.PathLike, regenerate_hint: str = "") -> dict[str, tuple]:
    """Check an OGBench `.npz`: every required key, consistent lengths, finite values, a final
    terminal. Returns the shape of each array. Raises `DatasetFileError` naming the problem."""
    path = Path(path)
    hint = f" {regenerate_hint}" if regenerate_hint else ""
    if not path.is_file():
        raise DatasetFileError(f"dataset file {path} does not exist.{hint}")
    try:
        with np.load(path) as file:
            missing = [k for k in REQUIRED_KEYS if k not in file.files]
            if missing:
                raise DatasetFileError(
                    f"dataset file {path} lacks the key(s) {missing}; an OGBench file holds {list(REQUIRED_KEYS)} "
                    f"(and button_states for scene/puzzle).{hint}"
                )
            arrays = {k: file[k] for k in file.files}
    except DatasetFileError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError) as error:
        raise DatasetFileError(f"dataset file {path} is truncated or not an .npz archive ({error}).{hint}") from error

    # Metadata entries (e.g. codrift's placeholder marker, a 0-d string) are not per-row data.
    arrays = {k: v for k, v in arrays.items() if not k.startswith(METADATA_PREFIX)}
    n = len(arrays["observations"])
    if n == 0:
        raise DatasetFileError(f"dataset file {path} holds no transitions.{hint}")
    for key, value in arrays.items():
        if value.ndim == 0 or len(value) != n:
            raise DatasetFileError(
                f"dataset file {path}: '{key}' has shape {value.shape} but 'observations' has {n} rows.{hint}"
            )
    if arrays["actions"].ndim != 2 or arrays["terminals"].ndim != 1:
        raise DatasetFileError(
            f"dataset file {path}: expected actions (N, act_dim) and terminals (N,), got "
            f"{arrays['actions'].shape} and {arrays['terminals'].shape}.{hint}"
        )
    for key in ("observations", "actions", "qpos", "qvel"):
        if np.issubdtype(arrays[key].dtype, np.floating) and not np.all(np.isfinite(arrays[key])):
            bad = int(np.argmax(~np.isfinite(arrays[key]).reshape(n, -1).all(-1)))
            raise DatasetFileError(f"dataset file {path}: '{key}' contains NaN or inf (first at row {bad}).{hint}")
    if not bool(arrays["terminals"][-1]):
        raise DatasetFileError(
            f"dataset file {path}: the last row is not a terminal, so the last trajectory is cut short.{hint}"
        )
    return {k: v.shape for k, v in arrays.items()}
