"""The task registry against the paper's benchmark lists, and its consistency."""

import dataclasses

import gymnasium
import ogbench  # noqa: F401  (registers the OGBench environments)
import pytest

from codrift.agents import AGENTS, get_agent
from codrift.cli import main
from codrift.tasks import TASKS, get_task, list_tasks, resolve_agent_config

STATE_DATASETS = [
    "antmaze-large-navigate", "antmaze-giant-navigate", "humanoidmaze-medium-navigate",
    "humanoidmaze-large-navigate", "antsoccer-arena-navigate", "cube-single-play", "cube-double-play",
    "scene-play", "puzzle-3x3-play", "puzzle-4x4-play",
]
PIXEL = ["visual-cube-single-play", "visual-cube-double-play", "visual-scene-play", "visual-puzzle-3x3-play",
         "visual-puzzle-4x4-play"]
D4RL_ANTMAZE = ["umaze", "umaze-diverse", "medium-play", "medium-diverse", "large-play", "large-diverse"]
ADROIT = [f"{env}-{kind}-v1" for env in ("pen", "door", "hammer", "relocate") for kind in ("human", "cloned", "expert")]
ONLINE = (
    [f"{d}-singletask-v0" for d in ("humanoidmaze-medium-navigate", "antsoccer-arena-navigate", "cube-double-play",
                                    "scene-play", "puzzle-4x4-play")]
    + [f"antmaze-{m}-v2" for m in D4RL_ANTMAZE]
    + [f"{env}-cloned-v1" for env in ("pen", "door", "hammer", "relocate")]
)


def test_the_paper_offline_suite_is_complete():
    expected = (
        [f"{d}-singletask-task{n}-v0" for d in STATE_DATASETS for n in range(1, 6)]
        + [f"{d}-singletask-task1-v0" for d in PIXEL]
        + [f"antmaze-{m}-v2" for m in D4RL_ANTMAZE]
        + ADROIT
    )
    assert len(expected) == 73
    registered = [t.name for t in list_tasks(setting="offline", include_extra=False)]
    assert sorted(registered) == sorted(expected)


def test_the_offline_to_online_suite_is_complete():
    assert sorted(t.name for t in list_tasks(setting="offline-to-online")) == sorted(ONLINE)
    for task in list_tasks(setting="offline-to-online"):
        assert task.steps == 1_000_000 and task.online_steps == 1_000_000


def test_names_are_unique_per_setting():
    keys = [(t.name, t.setting) for t in TASKS]
    assert len(keys) == len(set(keys))


@pytest.mark.parametrize("task", [t for t in TASKS if t.suite.startswith("ogbench")], ids=lambda t: t.name)
def test_every_ogbench_task_resolves_to_a_real_environment(task):
    from codrift.data.ogbench_data import parse_task

    parsed = parse_task(task.name)
    assert parsed.env_id == task.env_id and parsed.dataset == task.dataset
    assert task.env_id in gymnasium.registry
    assert gymnasium.registry[task.env_id].max_episode_steps == task.episode_length


def test_published_flags_where_the_issue_states_them():
    cases = {  # name: (discount, q_agg, FQL alpha, steps)
        "antmaze-giant-navigate-singletask-task3-v0": (0.995, "min", 10.0, 1_000_000),
        "antmaze-large-navigate-singletask-task1-v0": (0.99, "min", 10.0, 1_000_000),
        "humanoidmaze-large-navigate-singletask-task5-v0": (0.995, "mean", 30.0, 1_000_000),
        "puzzle-4x4-play-singletask-task4-v0": (0.99, "mean", 1000.0, 1_000_000),
        "visual-scene-play-singletask-task1-v0": (0.99, "mean", 100.0, 500_000),
        "antmaze-large-play-v2": (0.99, "mean", 3.0, 500_000),
        "door-cloned-v1": (0.99, "min", 30000.0, 500_000),
    }
    for name, values in cases.items():
        task = get_task(name)
        assert (task.discount, task.q_agg, task.fql_alpha, task.steps) == values, name
    assert get_task("relocate-cloned-v1", "offline-to-online").fql_alpha == 10000.0
    pen = get_task("pen-human-v1")
    assert pen.episode_length == 100 and pen.score_kind == "d4rl_normalized"
    assert (pen.reference_min, pen.reference_max) == (96.262799, 3076.8331017826877)


def test_every_agent_resolves_its_config_for_every_task():
    for name in AGENTS:
        agent_cls = get_agent(name)
        for task in TASKS:
            config = resolve_agent_config(agent_cls, task, action_dim=5, user={})
            fields = {f.name for f in dataclasses.fields(config)}
            if "discount" in fields:
                assert config.discount == task.discount
    codrift = resolve_agent_config(get_agent("codrift"), get_task("cube-single-play-singletask-task2-v0"), 5, {})
    assert codrift.alpha == pytest.approx(2 * 300 / 5)


def test_unknown_names_fail_with_suggestions():
    with pytest.raises(ValueError, match="did you mean cube-single-play-singletask-task2-v0"):
        get_task("cube-single-play-singletask-task2-v1")
    with pytest.raises(ValueError, match="offline-to-online setting only"):
        get_task("scene-play-singletask-v0")


def test_tasks_command_lists_and_filters(capsys):
    assert main(["tasks", "--suite", "d4rl-adroit"]) == 0
    out = capsys.readouterr().out
    assert "pen-human-v1" in out and "cube-single" not in out and "16 task(s)" in out
    assert main(["tasks", "--paper-only", "--setting", "offline"]) == 0
    assert "73 task(s)" in capsys.readouterr().out
