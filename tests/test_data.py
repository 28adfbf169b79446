import functools
import http.server
import threading

import mujoco
import numpy as np
import pytest

from codrift.data.files import DatasetFileError, save_npz_atomic, validate_ogbench_file
from codrift.data.generate import generate_dataset, parse_manipulation_dataset
from codrift.data.ogbench_data import (
    ACTION_CLIP,
    download_dataset,
    ensure_dataset,
    load_task,
    make_env,
    parse_task,
)

TASK = "cube-single-play-singletask-task2-v0"
STEPS = 101  # short episodes keep generation to a couple of seconds


@pytest.fixture(scope="module")
def cube_files(tmp_path_factory):
    out = tmp_path_factory.mktemp("cube")
    return generate_dataset("cube-single-play-v0", out, num_episodes=3, seed=0, episode_steps=STEPS,
                            show_progress=False)


def test_generated_file_has_ogbench_format(cube_files):
    with np.load(cube_files) as f:
        assert sorted(f.files) == ["actions", "observations", "qpos", "qvel", "terminals"]
        assert f["observations"].shape == (3 * STEPS, 28) and f["observations"].dtype == np.float32
        assert f["actions"].shape == (3 * STEPS, 5)
        assert f["qpos"].shape == (3 * STEPS, 21) and f["qvel"].shape == (3 * STEPS, 20)
        assert f["terminals"].dtype == bool
        assert np.flatnonzero(f["terminals"]).tolist() == [STEPS - 1, 2 * STEPS - 1, 3 * STEPS - 1]
        assert np.all(np.abs(f["actions"]) <= 1.0)
        # The oracle acts: the cube (qpos 14:17) is moved in at least one episode.
        assert np.ptp(f["qpos"][:, 14:17], axis=0).max() > 0.01
    with np.load(cube_files.with_name("cube-single-play-v0-val.npz")) as val:
        assert val["observations"].shape == (STEPS, 28)  # max(1, 3 // 10) episodes


def test_load_relabels_like_the_env(cube_files, tmp_path):
    # Put the cube exactly on task2's goal in one row, so the data holds a success to find.
    with np.load(cube_files) as f:
        arrays = {k: f[k].copy() for k in f.files}
    env = make_env(TASK)
    env.reset(seed=0)
    goal = env.unwrapped._data.mocap_pos[0].copy()
    arrays["qpos"][10, 14:17] = goal
    path = tmp_path / "cube-single-play-v0.npz"
    save_npz_atomic(path, arrays)
    save_npz_atomic(tmp_path / "cube-single-play-v0-val.npz",
                    dict(np.load(cube_files.with_name("cube-single-play-v0-val.npz"))))

    env, train, val = load_task(TASK, path)
    n = 3 * (STEPS - 1)  # the last row of each trajectory has no next state
    assert len(train) == n and len(val) == STEPS - 1
    assert train.arrays["next_observations"].shape == (n, 28)
    np.testing.assert_array_equal(train.arrays["next_observations"][:5], arrays["observations"][1:6])
    assert np.all(np.abs(train.arrays["actions"]) <= ACTION_CLIP)

    # The env's own success check, state by state, must agree with the relabelled rewards and masks.
    unwrapped = env.unwrapped
    kept = np.flatnonzero(~np.isin(np.arange(3 * STEPS), [STEPS - 1, 2 * STEPS - 1, 3 * STEPS - 1]))
    for row in [0, 10, 57, 150, n - 1]:
        unwrapped._data.qpos[:] = arrays["qpos"][kept[row]]
        mujoco.mj_forward(unwrapped._model, unwrapped._data)
        success = bool(np.all(unwrapped._compute_successes()))
        assert train.arrays["masks"][row] == (0.0 if success else 1.0), row
        assert train.arrays["rewards"][row] == (0.0 if success else -1.0), row
    assert train.arrays["masks"][10] == 0.0  # the planted success was found


def test_parse_task_names():
    task = parse_task(TASK)
    assert task.dataset == "cube-single-play-v0" and task.env_id == "cube-single-singletask-task2-v0"
    with pytest.raises(ValueError, match="did you mean"):
        parse_task("cube-single-play-singletask-task9-v0")
    with pytest.raises(ValueError, match="single-task name"):
        parse_task("cube-single-play-v0")
    with pytest.raises(ValueError, match="locomotion"):
        parse_manipulation_dataset("antmaze-large-navigate-v0")


@pytest.mark.parametrize("defect", ["missing_key", "wrong_shape", "nan", "truncated", "no_final_terminal"])
def test_malformed_files_are_rejected(cube_files, tmp_path, defect):
    with np.load(cube_files) as f:
        arrays = {k: f[k].copy() for k in f.files}
    path = tmp_path / "bad.npz"
    if defect == "missing_key":
        del arrays["qpos"]
        expected = "lacks the key"
    elif defect == "wrong_shape":
        arrays["actions"] = arrays["actions"][:-4]
        expected = "has shape"
    elif defect == "nan":
        arrays["observations"][7, 2] = np.nan
        expected = "NaN or inf .first at row 7"
    elif defect == "no_final_terminal":
        arrays["terminals"][-1] = False
        expected = "not a terminal"
    if defect == "truncated":
        path.write_bytes(cube_files.read_bytes()[:5000])
        expected = "truncated"
    else:
        save_npz_atomic(path, arrays)
    with pytest.raises(DatasetFileError, match=expected):
        validate_ogbench_file(path)


def test_missing_dataset_without_network_fails_clearly(tmp_path):
    # Port 9 on loopback refuses connections: a stand-in for "no network".
    with pytest.raises(DatasetFileError, match="codrift data generate cube-double-play-v0"):
        ensure_dataset("cube-double-play-v0", tmp_path, base_url="http://127.0.0.1:9")
    assert not list(tmp_path.glob("*.npz")) and not list(tmp_path.glob(".*part"))


def test_download_from_a_loopback_server(cube_files, tmp_path):
    handler = functools.partial(http.server.SimpleHTTPRequestHandler, directory=str(cube_files.parent))
    handler.log_message = lambda *a, **k: None
    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), handler)
    thread = threading.Thread(target=server.serve_forever, daemon=True)
    thread.start()
    try:
        path = ensure_dataset("cube-single-play-v0", tmp_path / "dl", base_url=f"http://127.0.0.1:{server.server_port}")
    finally:
        server.shutdown()
    assert path.read_bytes() == cube_files.read_bytes()
    assert (tmp_path / "dl" / "cube-single-play-v0-val.npz").exists()
    assert download_dataset("cube-single-play-v0", tmp_path / "dl", base_url="http://127.0.0.1:9") == path


def test_generated_cache_is_reused(tmp_path):
    first = ensure_dataset("puzzle-3x3-noisy-v0", tmp_path, generate_episodes=1, seed=5)
    assert "generated" in str(first) and (first.parent / "generation.json").exists()
    mtime = first.stat().st_mtime_ns
    assert ensure_dataset("puzzle-3x3-noisy-v0", tmp_path, generate_episodes=1, seed=5) == first
    assert first.stat().st_mtime_ns == mtime
    with np.load(first) as f:
        assert f["button_states"].shape == (1001, 9) and f["qpos"].shape == (1001, 23)
