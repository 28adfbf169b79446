"""Every OGBench suite end to end on this machine: env, a small dataset in the real file format,
a few training steps, one short evaluation, the score kind. Plus the pixel pieces (frame stacking,
random crop) and the guards around locomotion data that cannot be generated here.

Pixel envs render in software (about 5 env steps/s on 2 cores), so the pixel test uses two 12-step
episodes and caps its evaluation episode at 5 steps with a TimeLimit around the registry's env.
"""

import json

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import codrift.train as train_module
from codrift.agents.codrift import CoDriftAgent
from codrift.cli import main
from codrift.config import TrainConfig
from codrift.data.dataset import episode_starts, gather_transitions
from codrift.data.files import DatasetFileError, save_npz_atomic
from codrift.data.generate import generate_dataset, generation_record_path
from codrift.data.navigate import PLACEHOLDER_KEY, generate_navigate_episodes, make_collection_env
from codrift.data.ogbench_data import ensure_dataset, generated_dataset_dir
from codrift.pixels import FrameStack, make_random_crop, random_crop
from codrift.tasks import get_task, resolve_agent_config

TINY = dict(actor_hidden_dims=(32,), critic_hidden_dims=(32,), batch_size=8, num_samples=4)
TINY_FLAGS = ["--actor-hidden-dims", "32", "--critic-hidden-dims", "32", "--batch-size", "8", "--num-samples", "4"]


# --- pixel pieces -----------------------------------------------------------------------------

def _images(n, seed=0):
    return jnp.asarray(np.random.default_rng(seed).integers(0, 256, (n, 8, 8, 9)), jnp.uint8)


def test_random_crop_shifts_obs_and_next_obs_alike():
    obs = _images(16)
    batch = {"observations": obs, "next_observations": 255 - obs, "actions": jnp.ones((16, 2))}
    out = jax.jit(make_random_crop(padding=3, probability=1.0))(batch, jax.random.PRNGKey(0))
    assert out["observations"].shape == obs.shape and out["observations"].dtype == jnp.uint8
    # 255 - x commutes with cropping only if both arrays were cut at the same offset.
    np.testing.assert_array_equal(out["next_observations"], 255 - out["observations"])
    np.testing.assert_array_equal(out["actions"], batch["actions"])
    padded = np.pad(np.asarray(obs), ((0, 0), (3, 3), (3, 3), (0, 0)), mode="edge")
    offsets = []
    for i in range(16):  # each crop is exactly one window of the edge-padded image
        found = [(r, c) for r in range(7) for c in range(7)
                 if np.array_equal(padded[i, r:r + 8, c:c + 8], np.asarray(out["observations"][i]))]
        assert found, i
        offsets.append(found[0])
    assert len(set(offsets)) > 4  # per-sample offsets, not one shift for the batch


def test_random_crop_probability_zero_is_identity_and_half_mixes():
    obs = _images(4)
    batch = {"observations": obs, "next_observations": obs}
    same = make_random_crop(probability=0.0)(batch, jax.random.PRNGKey(3))
    np.testing.assert_array_equal(same["observations"], obs)
    half = jax.jit(make_random_crop(probability=0.5))
    changed = [not np.array_equal(half(batch, jax.random.PRNGKey(k))["observations"], obs) for k in range(40)]
    assert 8 < sum(changed) < 32  # one coin per batch, about half of the batches
    # Offset (pad, pad) is the identity crop.
    np.testing.assert_array_equal(random_crop(obs, jnp.full((4, 2), 3), 3), obs)
    with pytest.raises(ValueError, match="probability"):
        make_random_crop(probability=1.5)


def test_frame_stacking_within_episodes_numpy_and_jit():
    # Frames whose value is their row; trajectories of 3 and 4 transitions (OGBench's loaded layout).
    n = 7
    frames = np.arange(n, dtype=np.uint8)[:, None, None, None] * np.ones((1, 2, 2, 1), np.uint8)
    data = {"observations": frames, "next_observations": frames + 100, "actions": np.zeros((n, 1), np.float32),
            "rewards": np.zeros(n, np.float32), "masks": np.ones(n, np.float32),
            "episode_starts": episode_starts(np.array([0, 0, 1, 0, 0, 0, 1]))}
    assert data["episode_starts"].tolist() == [0, 0, 0, 3, 3, 3, 3]
    idx = np.arange(n)
    batch = gather_transitions(data, idx, 3)
    stacks = batch["observations"][:, 0, 0, :].tolist()
    assert stacks == [[0, 0, 0], [0, 0, 1], [0, 1, 2], [3, 3, 3], [3, 3, 4], [3, 4, 5], [4, 5, 6]]
    nexts = batch["next_observations"][:, 0, 0, :].tolist()
    assert nexts[0] == [0, 0, 100] and nexts[5] == [4, 5, 105]
    for t in range(n):  # the next stack is the stack one step later: older frames shift, next frame enters
        assert nexts[t][2] == t + 100
        if t not in (2, 6):  # inside a trajectory: equals the observation stack of row t + 1 up to its last frame
            assert nexts[t][:2] == stacks[t + 1][:2]
    jitted = jax.jit(lambda d, i: gather_transitions(d, i, 3))({k: jnp.asarray(v) for k, v in data.items()}, idx)
    np.testing.assert_array_equal(jitted["observations"], batch["observations"])
    np.testing.assert_array_equal(jitted["next_observations"], batch["next_observations"])


def test_frame_stack_wrapper_on_a_real_env():
    env = FrameStack(make_collection_env("pointmaze-medium-navigate-v0", 10), 3)
    assert env.observation_space.shape == (6,)
    ob, _ = env.reset(seed=0)
    np.testing.assert_array_equal(ob[:2], ob[4:])
    ob2, *_ = env.step(np.array([1.0, 0.0]))
    np.testing.assert_array_equal(ob2[:4], ob[2:])
    assert ob2[4] > ob[4]  # pushed in +x
    env.close()


def test_pixel_tasks_get_the_impala_encoder():
    pixel = resolve_agent_config(CoDriftAgent, get_task("visual-scene-play-singletask-task1-v0"), 5, {})
    state = resolve_agent_config(CoDriftAgent, get_task("scene-play-singletask-task1-v0"), 5, {})
    assert pixel.encoder == "impala_small" and state.encoder is None
    assert resolve_agent_config(CoDriftAgent, get_task("visual-scene-play-singletask-task1-v0"), 5,
                                {"encoder": None}).encoder is None  # the user still wins


# --- suites end to end --------------------------------------------------------------------------

def _train(tmp_path, task, dataset_dir, episodes, **changes):
    config = TrainConfig(task=task, steps=4, log_interval=2, eval_interval=4, eval_episodes=1, checkpoint_interval=4,
                         output_dir=str(tmp_path / "runs"), run_name="run", dataset_dir=str(dataset_dir),
                         dataset_episodes=episodes, progress=False, agent=TINY, **changes)
    run = train_module.train(config)
    return json.loads((run / "summary.json").read_text()), json.loads((run / "config.json").read_text())


def test_ogbench_pixel_suite_end_to_end(tmp_path, monkeypatch):
    task = get_task("visual-cube-single-play-singletask-task1-v0")
    folder = generated_dataset_dir(tmp_path, task.dataset, 2, 0)
    path = generate_dataset(task.dataset, folder, num_episodes=2, episode_steps=12, show_progress=False)
    with np.load(path) as f:
        assert f["observations"].shape == (24, 64, 64, 3) and f["observations"].dtype == np.uint8
        assert f["qpos"].shape == (24, 21) and f["actions"].shape == (24, 5)
        assert np.flatnonzero(f["terminals"]).tolist() == [11, 23]
        assert f["observations"].std() > 10  # a rendered scene, not a blank frame
    (folder / "generation.json").write_text(generation_record_path(path).read_text())

    real_env = train_module.make_eval_env
    monkeypatch.setattr(train_module, "make_eval_env", lambda t, *a: gymnasium.wrappers.TimeLimit(real_env(t, *a), 5))
    summary, config = _train(tmp_path, task.name, tmp_path, 2)
    assert config["agent"]["encoder"] == "impala_small" and config["agent"]["alpha"] == pytest.approx(2 * 300 / 5)
    assert config["observation_shape"] == [64, 64, 9] and config["dataset_transitions"] == 22
    assert summary["evaluations"][0]["episode_length"] == 5
    assert task.score_kind == "success" and summary["score"] == 100 * summary["final_success"]


def test_pointmaze_oracle_data_and_end_to_end(tmp_path):
    arrays = generate_navigate_episodes("pointmaze-medium-navigate-v0", 1, seed=0)
    assert arrays["observations"].shape == (1001, 2) and arrays["qpos"].shape == (1001, 2)
    assert arrays["qvel"].shape == (1001, 2) and arrays["terminals"].sum() == 1 and arrays["terminals"][-1]
    env = make_collection_env("pointmaze-medium-navigate-v0").unwrapped
    cells = {env.xy_to_ij(xy) for xy in arrays["qpos"]}
    assert len(cells) >= 8  # follows BFS subgoals across the maze (pure noise stays within a cell or two)
    assert PLACEHOLDER_KEY not in arrays

    task = "pointmaze-medium-navigate-singletask-task1-v0"
    summary, config = _train(tmp_path, task, tmp_path, 2)
    record = json.loads((generated_dataset_dir(tmp_path, "pointmaze-medium-navigate-v0", 2, 0)
                         / "generation.json").read_text())
    assert record["benchmark_data"] and record["policy"] == "oracle" and record["env_steps"] == 3 * 1001
    assert config["observation_shape"] == [2] and config["action_dim"] == 2 and config["agent"]["encoder"] is None
    assert config["dataset_transitions"] == 2 * 1000
    assert get_task(task).score_kind == "success" and summary["score"] is not None
    assert 1 <= summary["evaluations"][0]["episode_length"] <= 1000


def test_locomotion_data_cannot_be_generated_and_placeholders_never_pass_as_official(tmp_path, capsys):
    dataset = "antmaze-large-navigate-v0"
    with pytest.raises(DatasetFileError, match="expert policies.*--policy random"):
        ensure_dataset(dataset, tmp_path, generate_episodes=2)
    with pytest.raises(DatasetFileError, match="OGBench's servers.*cannot be generated"):
        ensure_dataset(dataset, tmp_path, base_url="http://127.0.0.1:9")
    assert main(["data", "generate", dataset, "--episodes", "2", "--out", str(tmp_path)]) == 2
    assert "trained SAC expert" in capsys.readouterr().err

    folder = generated_dataset_dir(tmp_path, dataset, 2, 0, placeholder=True)
    assert main(["data", "generate", dataset, "--policy", "random", "--episodes", "2", "--episode-steps", "60",
                 "--out", str(folder)]) == 0
    assert "NOT OGBench benchmark data" in capsys.readouterr().out
    train_path = folder / f"{dataset}.npz"
    with np.load(train_path) as f:
        assert f["observations"].shape == (120, 29) and f["qpos"].shape == (120, 15) and f["qvel"].shape == (120, 14)
        assert f["actions"].shape == (120, 8) and "NOT OGBench" in str(f[PLACEHOLDER_KEY])
        arrays = {k: f[k] for k in f.files}
    assert not json.loads(generation_record_path(train_path).read_text())["benchmark_data"]
    # Copied to where official files live, the placeholder is refused.
    save_npz_atomic(tmp_path / f"{dataset}.npz", arrays)
    save_npz_atomic(tmp_path / f"{dataset}-val.npz", arrays)
    with pytest.raises(DatasetFileError, match="placeholder data"):
        ensure_dataset(dataset, tmp_path)

    # Asked for explicitly, it trains (with a warning) through the registry's task and env.
    with pytest.warns(UserWarning, match="NOT OGBench benchmark data"):
        summary, config = _train(tmp_path, "antmaze-large-navigate-singletask-task1-v0", tmp_path, 2)
    assert "random-policy-placeholder" in config["dataset_path"]
    assert config["observation_shape"] == [29] and config["agent"]["q_agg"] == "min"
    assert summary["evaluations"][0]["episodes"] == 1 and summary["score"] is not None


@pytest.mark.parametrize("dataset,dims", [("humanoidmaze-medium-navigate-v0", (69, 21, 28, 27)),
                                          ("antsoccer-arena-navigate-v0", (42, 8, 22, 20))])
def test_placeholder_files_match_the_official_layout(dataset, dims):
    arrays = generate_navigate_episodes(dataset, 1, episode_steps=8, policy="random")
    ob, act, qpos, qvel = dims
    assert arrays["observations"].shape == (8, ob) and arrays["actions"].shape == (8, act)
    assert arrays["qpos"].shape == (8, qpos) and arrays["qvel"].shape == (8, qvel)
    assert arrays["observations"].dtype == np.float32 and arrays["terminals"].dtype == bool
    with pytest.raises(ValueError, match="expert"):
        generate_navigate_episodes(dataset, 1, policy="oracle")
