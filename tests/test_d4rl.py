"""D4RL suites on the maintained stack: Minari datasets built here from the real gymnasium-robotics
envs, original-format D4RL hdf5 files written here, the D4RL-like evaluation envs, and training
end to end through the CLI."""

import json
import sys

import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")
minari = pytest.importorskip("minari")
h5py = pytest.importorskip("h5py")
pytest.importorskip("gymnasium_robotics")

from codrift.cli import main  # noqa: E402
from codrift.data.d4rl_data import (  # noqa: E402
    load_d4rl,
    original_file,
    read_d4rl_file,
    split_episodes,
    to_dataset,
)
from codrift.data.files import DatasetFileError  # noqa: E402
from codrift.data.ogbench_data import ACTION_CLIP  # noqa: E402
from codrift.data.sources import load_benchmark, make_eval_env  # noqa: E402
from codrift.envs.d4rl_envs import ANTMAZE_EVAL_MAPS, MissingDependencyError  # noqa: E402
from codrift.tasks import get_task, list_tasks  # noqa: E402

ANTMAZE = "antmaze-umaze-v2"
PEN = "pen-human-v1"
TINY = ["--actor-hidden-dims", "32,32", "--critic-hidden-dims", "32,32", "--batch-size", "32", "--num-samples", "4"]


def _collect(dataset_id, env, episodes, policy):
    """Record real episodes with Minari's DataCollector into $MINARI_DATASETS_PATH."""
    collector = minari.DataCollector(env)
    rng = np.random.default_rng(0)
    for episode in range(episodes):
        collector.reset(seed=episode)
        done, t = False, 0
        while not done:
            _, _, terminated, truncated, _ = collector.step(policy(episode, t, rng))
            done, t = terminated or truncated, t + 1
    collector.create_dataset(dataset_id=dataset_id, algorithm_name="random and scripted actions (test)")
    collector.close()


def _ant_policy(env):
    def policy(episode, t, rng):
        if episode == 1 and t == 0:  # put the ant on the goal so the data holds goal steps
            inner = env.unwrapped
            qpos = inner.ant_env.data.qpos.copy()
            qpos[:2] = inner.goal
            inner.ant_env.set_state(qpos, np.zeros_like(inner.ant_env.data.qvel))
        if episode == 0:
            return np.ones(8, np.float32)  # at the action bound: the loader must clip it
        return 0.1 * rng.uniform(-1, 1, 8).astype(np.float32)
    return policy


@pytest.fixture(scope="module")
def minari_root(tmp_path_factory):
    root = tmp_path_factory.mktemp("minari")
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("MINARI_DATASETS_PATH", str(root))
        # AntMaze as Minari collected antmaze-umaze: a continuing task in the fixed-goal U maze.
        ant = gymnasium.make("AntMaze_UMaze-v4", maze_map=ANTMAZE_EVAL_MAPS["umaze"], continuing_task=True,
                             reset_target=False, max_episode_steps=40)
        _collect(get_task(ANTMAZE).dataset, ant, 5, _ant_policy(ant))
        # Pen as in D4RL: 100-step episodes (Minari's pen datasets use the same env id).
        pen = gymnasium.make("AdroitHandPen-v1", max_episode_steps=100)
        _collect(get_task(PEN).dataset, pen, 3, lambda ep, t, rng: rng.uniform(-1, 1, 24).astype(np.float32))
    return root


def test_registry_rows_name_installed_envs_and_minari_ids():
    import gymnasium_robotics
    from minari.dataset.minari_dataset import parse_dataset_id

    gymnasium.register_envs(gymnasium_robotics)
    rows = list_tasks("d4rl-antmaze", "offline") + list_tasks("d4rl-adroit", "offline")
    assert len(rows) == 18
    dims = {"AdroitHandPen-v1": (45, 24), "AdroitHandDoor-v1": (39, 28), "AdroitHandHammer-v1": (46, 26),
            "AdroitHandRelocate-v1": (39, 30)}
    for task in rows:
        namespace, name, _ = parse_dataset_id(task.dataset)
        env_name = task.name.split("-")[0]
        assert namespace == f"D4RL/{env_name}" and task.name.startswith(f"{env_name}-{name}")
        spec = gymnasium.spec(task.env_id)
        if task.suite == "d4rl-antmaze":
            assert spec.max_episode_steps == task.episode_length
            assert spec.kwargs["maze_map"] is not None
        else:
            assert task.episode_length == (100 if env_name == "pen" else 200)
    for env_id, (obs_dim, act_dim) in dims.items():
        task = next(t for t in rows if t.env_id == env_id)
        env = make_eval_env(task)
        assert env.observation_space.shape == (obs_dim,) and env.action_space.shape == (act_dim,)
        assert env.spec.max_episode_steps == task.episode_length


def test_antmaze_minari_data_in_d4rl_layout_with_fql_labels(minari_root):
    task = get_task(ANTMAZE)
    env, train, val, path = load_d4rl(task, minari_root)
    assert path == minari_root / "D4RL/antmaze/umaze-v1"
    assert env.observation_space.shape == (29,) and train.observation_dim == 29 and train.action_dim == 8
    episodes = list(minari.MinariDataset(str(path / "data")).iterate_episodes())
    assert len(val) == len(episodes[-1].actions) and len(train) == sum(len(e.actions) for e in episodes[:-1])

    first = episodes[0]
    flat = np.concatenate([first.observations["achieved_goal"], first.observations["observation"]], -1)
    n = len(first.actions)
    np.testing.assert_allclose(train.arrays["observations"][:n], flat[:-1], rtol=1e-6)
    np.testing.assert_allclose(train.arrays["next_observations"][:n], flat[1:], rtol=1e-6)
    assert np.all(train.arrays["actions"][:n] == np.float32(ACTION_CLIP))  # the all-ones episode, clipped

    goal = episodes[1]
    assert goal.rewards.sum() > 0, "episode 1 is put on the goal"
    rows = slice(n, n + len(goal.actions))
    np.testing.assert_allclose(train.arrays["rewards"][rows], goal.rewards - 1.0)
    np.testing.assert_array_equal(train.arrays["masks"][rows], (goal.rewards <= 0).astype(np.float32))


def test_antmaze_eval_env_is_d4rl_like():
    env = make_eval_env(get_task(ANTMAZE))
    observation, _ = env.reset(seed=0)
    inner = env.unwrapped
    assert observation.shape == (29,) and env.spec.max_episode_steps == 700
    start = inner.maze.cell_rowcol_to_xy(np.array([3, 1]))
    assert np.linalg.norm(observation[:2] - start) <= 0.25 * 4 * np.sqrt(2) + 1e-6  # the fixed start cell
    _, reward, terminated, _, info = env.step(np.zeros(8, np.float32))
    assert reward == 0 and not terminated and not info["success"]
    qpos, qvel = inner.ant_env.data.qpos.copy(), np.zeros_like(inner.ant_env.data.qvel)
    qpos[:2] = inner.goal
    inner.ant_env.set_state(qpos, qvel)
    observation, reward, terminated, _, info = env.step(np.zeros(8, np.float32))
    assert info["success"] and terminated and reward == 1  # D4RL's evaluation ends at the goal
    np.testing.assert_allclose(observation[:15], inner.ant_env.data.qpos, rtol=1e-6)  # D4RL's qpos, qvel order


def test_pen_episodes_are_100_steps_and_end_when_the_pen_drops():
    env = make_eval_env(get_task(PEN))
    inner = env.unwrapped
    env.reset(seed=0)
    steps, done = 0, False
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(24, np.float32))
        steps, done = steps + 1, terminated or truncated
    assert steps == 100 and truncated and not terminated  # holding still keeps the pen in hand
    env.reset(seed=0)
    rng, steps, done = np.random.default_rng(0), 0, False
    while not done:
        _, _, terminated, truncated, _ = env.step(rng.uniform(-1, 1, 24).astype(np.float32))
        steps, done = steps + 1, terminated or truncated
        assert terminated == (inner.data.xpos[inner.obj_body_id][2] < 0.075)


def test_door_reward_is_d4rls_dense_reward():
    """The reward the eval env returns equals D4RL's door formula (hand_manipulation_suite door_v0),
    recomputed here from the simulator state."""
    env = make_eval_env(get_task("door-human-v1"))
    inner = env.unwrapped
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    for _ in range(30):
        _, reward, _, _, _ = env.step(rng.uniform(-1, 1, 28).astype(np.float32))
        handle, palm = inner.data.site_xpos[inner.handle_site_id], inner.data.site_xpos[inner.grasp_site_id]
        door = float(inner.data.qpos[inner.door_hinge_addrs])
        expected = -0.1 * np.linalg.norm(palm - handle) - 0.1 * (door - 1.57) ** 2 - 1e-5 * np.sum(inner.data.qvel ** 2)
        expected += 2 * (door > 0.2) + 8 * (door > 1.0) + 10 * (door > 1.35)
        assert reward == pytest.approx(expected, abs=1e-9)


def test_train_pen_end_to_end_with_normalized_score(minari_root, tmp_path, capsys):
    task = get_task(PEN)
    args = ["train", "--task", PEN, "--dataset-dir", str(minari_root), "--steps", "40", "--log-interval", "20",
            "--eval-interval", "40", "--eval-episodes", "1", "--output-dir", str(tmp_path), "--run-name", "pen",
            "--no-progress", *TINY]
    assert main(args) == 0
    summary = json.loads((tmp_path / "pen" / "summary.json").read_text())
    (final,) = summary["evaluations"]
    assert 1 <= final["episode_length"] <= 100
    by_hand = 100 * (final["return"] - 96.262799) / (3076.8331017826877 - 96.262799)
    assert final["normalized_return"] == pytest.approx(by_hand) and summary["score"] == pytest.approx(by_hand)
    config = json.loads((tmp_path / "pen" / "config.json").read_text())
    assert config["agent"]["q_agg"] == "min" and config["observation_dim"] == 45

    capsys.readouterr()
    assert main(["eval", str(tmp_path / "pen"), "--episodes", "1"]) == 0
    assert '"normalized_return"' in capsys.readouterr().out


def test_train_antmaze_end_to_end_scores_success(minari_root, tmp_path):
    args = ["train", "--task", ANTMAZE, "--dataset-dir", str(minari_root), "--steps", "20", "--log-interval", "20",
            "--eval-interval", "20", "--eval-episodes", "1", "--output-dir", str(tmp_path), "--run-name", "ant",
            "--no-progress", *TINY]
    assert main(args) == 0
    summary = json.loads((tmp_path / "ant" / "summary.json").read_text())
    (final,) = summary["evaluations"]
    assert summary["score"] == 100 * final["success"]
    assert final["success"] == 1.0 or final["episode_length"] == 700  # it ends at the goal or at the time limit
    assert json.loads((tmp_path / "ant" / "config.json").read_text())["observation_dim"] == 29


def _write_d4rl_file(path, episodes=3, length=30, terminal_at=None, next_observations=False, **override):
    """A pen file in D4RL's flat format, from real pen-env rollouts (timeouts end the episodes)."""
    env = gymnasium.make("AdroitHandPen-v1", max_episode_steps=length)
    rng = np.random.default_rng(0)
    rows = {k: [] for k in ("observations", "actions", "rewards", "terminals", "timeouts", "next_observations")}
    for episode in range(episodes):
        observation, _ = env.reset(seed=episode)
        for t in range(length):
            action = rng.uniform(-1, 1, 24).astype(np.float32)
            following, reward, _, _, _ = env.step(action)
            terminal = terminal_at == (episode, t)
            for key, value in (("observations", observation), ("actions", action), ("rewards", reward),
                               ("terminals", terminal), ("timeouts", t == length - 1 and not terminal),
                               ("next_observations", following)):
                rows[key].append(value)
            observation = following
            if terminal:
                break
    arrays = {k: np.asarray(v, np.float32 if k not in ("terminals", "timeouts") else bool) for k, v in rows.items()}
    if not next_observations:
        del arrays["next_observations"]
    arrays.update(override)
    with h5py.File(path, "w") as file:
        for key, value in arrays.items():
            if value is not None:
                file.create_dataset(key, data=value)
    return arrays


def test_original_d4rl_file_shifts_within_episodes(tmp_path):
    task = get_task(PEN)
    path = tmp_path / "pen-human-v1.hdf5"
    arrays = _write_d4rl_file(path, terminal_at=(1, 9))  # episode 1 ends early on a terminal
    assert original_file(task, tmp_path) == path and original_file(task, path) == path
    episodes = read_d4rl_file(path)
    assert [len(e["actions"]) for e in episodes] == [29, 10, 29]  # timeout rows dropped, the terminal row kept
    data = to_dataset(task, episodes, str(path))
    n = len(arrays["observations"])
    kept = [i for i in range(n) if not arrays["timeouts"][i]]
    np.testing.assert_array_equal(data.arrays["observations"], arrays["observations"][kept])
    shifted = [i + 1 for i in kept]
    np.testing.assert_array_equal(data.arrays["next_observations"][:29], arrays["observations"][shifted[:29]])
    assert data.arrays["masks"][38] == 0 and data.arrays["masks"].sum() == len(data) - 1
    np.testing.assert_array_equal(data.arrays["rewards"], arrays["rewards"][kept])  # adroit rewards as they are
    train, val = split_episodes(episodes, str(path))
    assert len(train) == 2 and len(val) == 1

    with_next = tmp_path / "with-next.hdf5"
    arrays = _write_d4rl_file(with_next, next_observations=True)
    data = to_dataset(task, read_d4rl_file(with_next), str(with_next))
    assert len(data) == len(arrays["observations"])
    np.testing.assert_array_equal(data.arrays["next_observations"], arrays["next_observations"])


def test_original_file_evaluates_only_with_d4rl(tmp_path):
    try:
        import d4rl  # noqa: F401
        pytest.skip("d4rl is installed here")
    except ImportError:
        pass
    path = tmp_path / "pen-human-v1.hdf5"
    _write_d4rl_file(path)
    with pytest.raises(MissingDependencyError, match="needs the `d4rl` package"):
        load_benchmark(get_task(PEN), dataset_dir=path)
    assert main(["train", "--task", PEN, "--dataset-dir", str(path), "--output-dir", str(tmp_path)]) == 2


@pytest.mark.parametrize("override, message", [
    ({"timeouts": None}, r"lacks \['timeouts'\]"),
    ({"rewards": np.zeros((90, 1), np.float32)}, r"'rewards' has shape \(90, 1\)"),
    ({"actions": np.zeros((80, 24), np.float32)}, "'actions' has shape"),
])
def test_malformed_d4rl_files_are_refused(tmp_path, override, message):
    path = tmp_path / "bad.hdf5"
    _write_d4rl_file(path, **override)
    with pytest.raises(DatasetFileError, match=message):
        read_d4rl_file(path)


def test_nan_and_non_hdf5_files_are_refused(tmp_path):
    path = tmp_path / "nan.hdf5"
    observations = _write_d4rl_file(path)["observations"].copy()
    observations[7, 3] = np.nan
    with h5py.File(path, "r+") as file:
        file["observations"][...] = observations
    with pytest.raises(DatasetFileError, match=r"'observations' contains NaN or inf \(first at row 7\)"):
        read_d4rl_file(path)
    junk = tmp_path / "junk.hdf5"
    junk.write_bytes(b"not hdf5")
    with pytest.raises(DatasetFileError, match="not an hdf5 file"):
        read_d4rl_file(junk)


def test_missing_minari_dataset_says_where_and_how(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("HF_HUB_OFFLINE", "1")  # never download at test time, even where a network exists
    with pytest.raises(FileNotFoundError) as error:
        load_d4rl(get_task(PEN), tmp_path)
    text = str(error.value)
    assert "D4RL/pen/human-v2" in text and str(tmp_path) in text and "minari download D4RL/pen/human-v2" in text
    assert main(["train", "--task", PEN, "--dataset-dir", str(tmp_path), "--output-dir", str(tmp_path)]) == 2
    assert "minari download" in capsys.readouterr().err
    other_file = tmp_path / "pen.npz"
    other_file.write_bytes(b"")
    with pytest.raises(ValueError, match="is a file"):
        load_d4rl(get_task(PEN), other_file)


def test_missing_optional_dependency_names_the_extra(monkeypatch, tmp_path):
    monkeypatch.setitem(sys.modules, "minari", None)  # makes `import minari` fail
    with pytest.raises(MissingDependencyError, match=r"pip install 'codrift\[d4rl\]'") as error:
        load_d4rl(get_task(PEN), tmp_path)
    assert isinstance(error.value, ValueError)  # the CLI reports it as a usage error (exit 2)


def test_antmaze_data_from_another_maze_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    medium = gymnasium.make("AntMaze_Medium-v4", continuing_task=True, reset_target=False, max_episode_steps=5)
    _collect(get_task(ANTMAZE).dataset, medium, 2, lambda ep, t, rng: rng.uniform(-1, 1, 8).astype(np.float32))
    with pytest.raises(DatasetFileError, match="walls differ"):
        load_d4rl(get_task(ANTMAZE), tmp_path)


class _OldGymPen:
    """The gym < 0.26 API that `d4rl` environments have (seed(), reset() -> obs, 4-tuple step with
    TimeLimit.truncated), over the real pen env, to check the adapter used for the original envs."""

    def __init__(self, limit):
        self.env = gymnasium.make("AdroitHandPen-v1", max_episode_steps=limit)
        self.observation_space, self.action_space, self._seed = self.env.observation_space, self.env.action_space, None

    def seed(self, seed):
        self._seed = seed

    def reset(self):
        observation, _ = self.env.reset(seed=self._seed)
        return observation

    def step(self, action):
        observation, reward, terminated, truncated, info = self.env.step(action)
        info = {"goal_achieved": bool(info["success"]), **({"TimeLimit.truncated": True} if truncated else {})}
        return observation, reward, terminated or truncated, info


def test_legacy_gym_adapter_gives_gymnasium_api():
    from codrift.envs.d4rl_envs import LegacyGymEnv
    from codrift.evaluation import evaluate

    env = LegacyGymEnv(_OldGymPen(limit=5), antmaze=False)
    assert isinstance(env.action_space, gymnasium.spaces.Box) and env.observation_space.shape == (45,)
    first, info = env.reset(seed=3)
    again, _ = env.reset(seed=3)
    np.testing.assert_array_equal(first, again)
    assert first.dtype == np.float32 and info == {"success": False}
    for t in range(5):
        _, reward, terminated, truncated, info = env.step(np.zeros(24, np.float32))
    assert truncated and not terminated and info["success"] is False and isinstance(reward, float)
    result = evaluate(lambda o, s: np.zeros(24, np.float32), env, 2, task=get_task(PEN))
    assert result["episode_length"] == 5 and "normalized_return" in result


def test_minari_data_of_another_env_is_refused(tmp_path, monkeypatch):
    monkeypatch.setenv("MINARI_DATASETS_PATH", str(tmp_path))
    pen = gymnasium.make("AdroitHandPen-v1", max_episode_steps=5)
    _collect(get_task("door-human-v1").dataset, pen, 2, lambda ep, t, rng: rng.uniform(-1, 1, 24).astype(np.float32))
    with pytest.raises(DatasetFileError, match="dimension 45 and actions of 24.*39 and 28"):
        load_d4rl(get_task("door-human-v1"), tmp_path)


def test_antmaze_offline_to_online_runs_by_its_registered_name(minari_root, tmp_path):
    # The registered offline-to-online row, with a tiny schedule: the online phase steps the D4RL-like
    # env and labels its transitions as the offline data is labelled (reward r - 1, mask 1 - terminal).
    args = ["train", "--task", ANTMAZE, "--setting", "offline-to-online", "--dataset-dir", str(minari_root),
            "--steps", "20", "--online-steps", "60", "--log-interval", "20", "--eval-interval", "60",
            "--checkpoint-interval", "20", "--eval-episodes", "1", "--output-dir", str(tmp_path), "--no-progress",
            *TINY]
    assert main(args) == 0
    run = tmp_path / ANTMAZE / "codrift-online-seed0"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["offline_score"] is not None and summary["online_score"] is not None
    chunks = sorted((run / "replay").glob("online-*.npz"))
    rows = {k: np.concatenate([np.load(c)[k] for c in chunks]) for k in ("rewards", "masks")}
    assert len(rows["rewards"]) == 60
    assert set(np.unique(rows["rewards"])) <= {-1.0, 0.0}
    np.testing.assert_array_equal(rows["masks"] == 0, rows["rewards"] == 0)  # terminal exactly at the goal
    assert json.loads((run / "config.json").read_text())["task"]["setting"] == "offline-to-online"
