"""What a run writes besides checkpoints: JSON files (atomic), JSONL + CSV metrics, TensorBoard."""

from __future__ import annotations

import csv
import json
import math
import os
import tempfile
from pathlib import Path
from typing import Any


def write_json_atomic(path: str | os.PathLike, data: Any) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            json.dump(data, f, indent=2, sort_keys=True)
            f.write("\n")
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def read_jsonl(path: str | os.PathLike) -> list[dict]:
    path = Path(path)
    if not path.exists():
        return []
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


class MetricsLog:
    """Append-only `<name>.jsonl` and `<name>.csv` per stream, flushed per row, and TensorBoard events.

    Appending one flushed line at a time means a killed run keeps every row written before the kill.
    """

    def __init__(self, run_dir: str | os.PathLike, tensorboard: bool = True) -> None:
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._writer = None
        if tensorboard:
            from tensorboardX import SummaryWriter

            self._writer = SummaryWriter(str(self.run_dir / "tensorboard"))

    def write(self, stream: str, step: int, metrics: dict[str, float]) -> None:
        row = {"step": int(step), **{k: float(v) for k, v in metrics.items()}}
        with open(self.run_dir / f"{stream}.jsonl", "a") as f:
            f.write(json.dumps(row) + "\n")
        csv_path = self.run_dir / f"{stream}.csv"
        new = not csv_path.exists()
        with open(csv_path, "a", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=list(row), extrasaction="ignore")
            if new:
                writer.writeheader()
            writer.writerow(row)
        if self._writer is not None:
            for key, value in row.items():
                if key != "step" and math.isfinite(value):
                    self._writer.add_scalar(f"{stream}/{key}", value, step)
            self._writer.flush()

    def drop_after(self, stream: str, step: int) -> int:
        """Remove the rows of `stream` past `step` (both files, rewritten atomically); returns how many.

        A resumed run calls this for the rows an interrupted run logged after its last checkpoint:
        their training state is gone, and the resumed run logs those steps again."""
        rows = read_jsonl(self.run_dir / f"{stream}.jsonl")
        kept = [row for row in rows if row["step"] <= step]
        if len(kept) == len(rows):
            return 0
        for suffix in ("jsonl", "csv"):
            path = self.run_dir / f"{stream}.{suffix}"
            fd, tmp = tempfile.mkstemp(dir=self.run_dir, prefix=f".{path.name}.", suffix=".tmp")
            with os.fdopen(fd, "w", newline="") as f:
                if suffix == "jsonl":
                    f.writelines(json.dumps(row) + "\n" for row in kept)
                elif kept:
                    writer = csv.DictWriter(f, fieldnames=list(kept[0]), extrasaction="ignore")
                    writer.writeheader()
                    writer.writerows(kept)
                f.flush()
                os.fsync(f.fileno())
            os.replace(tmp, path)
        return len(rows) - len(kept)

    def close(self) -> None:
        if self._writer is not None:
            self._writer.close()
