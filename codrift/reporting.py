"""Tables from finished runs: every `summary.json` below a folder, grouped by task and agent."""

from __future__ import annotations

import json
import math
import os
from pathlib import Path
from typing import Any

import numpy as np


def collect_summaries(root: str | os.PathLike) -> list[dict[str, Any]]:
    """Every run summary below `root` (runs still in progress have none and are skipped)."""
    root = Path(root).expanduser()
    if not root.is_dir():
        raise FileNotFoundError(f"{root} is not a directory of codrift runs")
    summaries = []
    for path in sorted(root.rglob("summary.json")):
        try:
            summary = json.loads(path.read_text())
        except json.JSONDecodeError as error:
            raise ValueError(f"{path} is not valid JSON ({error}); delete it and rerun that run to rewrite it")
        summaries.append({**summary, "run_dir": str(path.parent)})
    return summaries


def aggregate(summaries: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per (task, agent): seeds, score mean and sample std, mean wall time and steps/s."""
    groups: dict[tuple[str, str], list[dict[str, Any]]] = {}
    for summary in summaries:
        if summary.get("score") is not None:
            groups.setdefault((summary["task"], summary["agent"]), []).append(summary)
    rows = []
    for (task, agent), runs in sorted(groups.items()):
        scores = np.array([r["score"] for r in runs], dtype=float)
        rates = [r["update_steps_per_s"] for r in runs if r.get("update_steps_per_s")]
        rows.append({
            "task": task,
            "agent": agent,
            "seeds": sorted(r["seed"] for r in runs),
            "score_mean": float(scores.mean()),
            "score_std": float(scores.std(ddof=1)) if len(scores) > 1 else math.nan,
            "wall_time_s": float(np.mean([r["wall_time_s"] for r in runs])),
            "update_steps_per_s": float(np.mean(rates)) if rates else math.nan,
        })
    return rows


def markdown_table(rows: list[dict[str, Any]]) -> str:
    lines = ["| task | agent | seeds | score (mean +- std) | wall time (s) | update steps/s |",
             "| --- | --- | --- | --- | --- | --- |"]
    for row in rows:
        std = "" if math.isnan(row["score_std"]) else f" +- {row['score_std']:.1f}"
        rate = "n/a" if math.isnan(row["update_steps_per_s"]) else f"{row['update_steps_per_s']:.1f}"
        lines.append(f"| {row['task']} | {row['agent']} | {len(row['seeds'])} | {row['score_mean']:.1f}{std} "
                     f"| {row['wall_time_s']:.0f} | {rate} |")
    return "\n".join(lines)
