import json
import shlex

import pytest

from codrift.cli import build_parser, main
from codrift.records import write_json_atomic
from codrift.reporting import aggregate, collect_summaries
from codrift.sweeps import parse_seeds


def _summary(root, task, agent, seed, score):
    write_json_atomic(root / task / f"{agent}-seed{seed}" / "summary.json", {
        "task": task, "agent": agent, "seed": seed, "score": score, "wall_time_s": 10.0 * (seed + 1),
        "update_steps_per_s": 50.0,
    })


def test_report_groups_seeds_and_computes_mean_and_std(tmp_path, capsys):
    for seed, score in enumerate([40.0, 60.0, 80.0]):
        _summary(tmp_path, "scene-play-singletask-task1-v0", "codrift", seed, score)
    _summary(tmp_path, "scene-play-singletask-task1-v0", "bc", 0, 10.0)
    rows = aggregate(collect_summaries(tmp_path))
    codrift = next(r for r in rows if r["agent"] == "codrift")
    assert codrift["seeds"] == [0, 1, 2] and codrift["score_mean"] == pytest.approx(60.0)
    assert codrift["score_std"] == pytest.approx(20.0) and codrift["wall_time_s"] == pytest.approx(20.0)
    assert main(["report", str(tmp_path), "--json", str(tmp_path / "table.json")]) == 0
    out = capsys.readouterr().out
    assert "| scene-play-singletask-task1-v0 | codrift | 3 | 60.0 +- 20.0 | 20 | 50.0 |" in out
    assert len(json.loads((tmp_path / "table.json").read_text())) == 2


def test_report_on_a_missing_folder_is_a_clear_error(tmp_path, capsys):
    assert main(["report", str(tmp_path / "nope")]) == 2
    assert "not a directory of codrift runs" in capsys.readouterr().err


def test_sweep_prints_one_runnable_command_per_task_and_seed(capsys):
    assert main(["sweep", "--suite", "ogbench-pixel", "--seeds", "0-2", "--", "--steps", "1000"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert len(lines) == 5 * 3
    words = shlex.split(lines[0])
    assert words[:2] == ["codrift", "train"] and words[-2:] == ["--steps", "1000"]
    parsed = build_parser().parse_args(words[1:])  # every line is a valid `codrift train` command
    assert parsed.task == "visual-cube-single-play-singletask-task1-v0" and parsed.seed == 0
    assert main(["sweep", "--seeds", "0-7"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 73 * 8


def test_seed_lists():
    assert parse_seeds("0-3,8") == [0, 1, 2, 3, 8]
    with pytest.raises(ValueError, match="bad seed list"):
        parse_seeds("3-1")
