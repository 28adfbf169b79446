"""The online phase (codrift/online.py), its replay buffer (codrift/data/replay.py) and RLPD, on
real OGBench environments with tiny generated datasets and tiny networks."""

import json

import jax
import numpy as np
import pytest
from flax.serialization import to_state_dict

from codrift import online
from codrift.agents import get_agent
from codrift.cli import main
from codrift.config import TrainConfig
from codrift.data.dataset import Dataset
from codrift.data.generate import generate_dataset
from codrift.data.ogbench_data import generated_dataset_dir
from codrift.data.replay import KEYS, ReplayBuffer, chunk_ranges, restore_online, save_online_chunk
from codrift.records import read_jsonl
from codrift.tasks import get_task, list_tasks, resolve_agent_config
from codrift.train import load_run, train

CUBE = "cube-single-play-singletask-task2-v0"  # 200-step episodes: a short online run crosses a time limit
TINY = {"actor_hidden_dims": (32, 32), "critic_hidden_dims": (32, 32), "batch_size": 32, "num_samples": 4}


@pytest.fixture(scope="module", autouse=True)
def compilation_cache(tmp_path_factory):
    """Each `train` call builds new agent objects, so jit recompiles the same programs; a persistent
    cache for this module compiles each once (about 40 s saved on two cores)."""
    from jax.experimental.compilation_cache import compilation_cache as cache

    names = ("jax_compilation_cache_dir", "jax_persistent_cache_min_compile_time_secs",
             "jax_persistent_cache_min_entry_size_bytes")
    old = {name: getattr(jax.config, name) for name in names}
    for name, value in zip(names, (str(tmp_path_factory.mktemp("jax-cache")), 0, 0)):
        jax.config.update(name, value)
    cache.reset_cache()
    yield
    for name, value in old.items():
        jax.config.update(name, value)
    cache.reset_cache()


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    for dataset in ("cube-single-play-v0", "scene-play-v0"):
        generate_dataset(dataset, generated_dataset_dir(root, dataset, 2, 0), num_episodes=2, episode_steps=101,
                         show_progress=False)
    return root


def cube_config(dataset_dir, tmp_path, **changes) -> TrainConfig:
    """40 offline steps, then 250 online steps into a ring of 120 online rows (so it overflows)."""
    values = dict(task=CUBE, steps=40, online_steps=250, online_capacity=120, log_interval=50, eval_interval=125,
                  eval_episodes=1, checkpoint_interval=60, output_dir=str(tmp_path), run_name="run",
                  dataset_dir=str(dataset_dir), dataset_episodes=2, progress=False, agent=TINY)
    values.update(changes)
    return TrainConfig(**values)


@pytest.fixture(scope="module")
def reference_run(dataset_dir, tmp_path_factory):
    return train(cube_config(dataset_dir, tmp_path_factory.mktemp("runs"), run_name="reference"))


def online_rows(run_dir) -> dict[str, np.ndarray]:
    chunks = chunk_ranges(run_dir / "replay")
    loaded = [np.load(path) for _, _, path in chunks]
    return {k: np.concatenate([c[k] for c in loaded]) for k in KEYS}


def fake_dataset(n: int, seed: int = 0) -> Dataset:
    rng = np.random.default_rng(seed)
    return Dataset.from_arrays({
        "observations": rng.normal(size=(n, 3)).astype(np.float32),
        "actions": rng.uniform(-1, 1, (n, 2)).astype(np.float32),
        "rewards": np.full(n, -1.0, np.float32), "masks": np.ones(n, np.float32),
        "next_observations": rng.normal(size=(n, 3)).astype(np.float32)})


def transitions(first: int, count: int) -> dict[str, np.ndarray]:
    """Online rows whose reward is their arrival number, so eviction order is visible."""
    data = fake_dataset(count, seed=first + 1).arrays
    return {**data, "rewards": np.arange(first, first + count, dtype=np.float32)}


def test_buffer_keeps_offline_data_and_evicts_oldest_online_rows(tmp_path):
    offline = fake_dataset(50)
    buffer = ReplayBuffer(offline, online_capacity=8)
    rows = transitions(0, 13)
    for i in range(13):
        buffer.add({k: v[i] for k, v in rows.items()})
    assert len(buffer) == 58 and buffer.online_added == 13 and buffer.online_size == 8
    assert np.array_equal(buffer.online_rows(5, 13)["rewards"], np.arange(5, 13))  # oldest five went first
    with pytest.raises(ValueError, match="not all in the buffer"):
        buffer.online_rows(4, 13)
    assert buffer.offline["observations"] is offline.arrays["observations"]  # held once, never written

    batch = buffer.sample(4000, np.random.default_rng(0))
    from_online = batch["rewards"] >= 0  # offline rewards are -1
    assert abs(from_online.mean() - 8 / 58) < 0.03  # uniform over all stored rows
    assert set(batch["rewards"][from_online].tolist()) == set(range(5, 13))
    balanced = buffer.sample(64, np.random.default_rng(0), balanced=True)
    assert (balanced["rewards"] >= 0).sum() == 32

    # extend() is the same as that many add() calls, also when it wraps the ring more than once.
    other = ReplayBuffer(offline, online_capacity=8)
    other.extend(transitions(0, 5))
    other.extend({k: v[5:] for k, v in rows.items()})
    for key in KEYS:
        assert np.array_equal(other.online[key], buffer.online[key])

    # The ring grows by doubling while it fills (memory is spent only on rows in use).
    growing = ReplayBuffer(offline, online_capacity=2500)
    assert len(growing.online["rewards"]) == 1024
    many = transitions(0, 3000)
    growing.extend({k: v[:1000] for k, v in many.items()})
    for i in range(1000, 1100):
        growing.add({k: v[i] for k, v in many.items()})
    growing.extend({k: v[1100:] for k, v in many.items()})
    assert len(growing.online["rewards"]) == 2500 and growing.online_size == 2500
    assert np.array_equal(growing.online_rows(500, 3000)["rewards"], np.arange(500, 3000))

    # Append-only chunks rebuild the same ring; chunks past the resumed step are dropped.
    chunked = ReplayBuffer(offline, online_capacity=8)
    save_online_chunk(tmp_path, chunked, 0)  # nothing added: no file
    assert chunk_ranges(tmp_path) == []
    for first, end in ((0, 6), (6, 11), (11, 13)):
        chunked.extend({k: v[first:end] for k, v in rows.items()})
        save_online_chunk(tmp_path, chunked, first)
    restored = ReplayBuffer(offline, online_capacity=8)
    restore_online(tmp_path, restored, 11)
    assert restored.online_added == 11 and [r[:2] for r in chunk_ranges(tmp_path)] == [(0, 6), (6, 11)]
    assert np.array_equal(restored.online_rows(3, 11)["rewards"], np.arange(3, 11))
    with pytest.raises(FileNotFoundError, match="incomplete"):
        restore_online(tmp_path, ReplayBuffer(offline, 8), 12)


def test_online_loop_on_a_real_env_adds_the_expected_transitions(reference_run):
    run = reference_run
    summary = json.loads((run / "summary.json").read_text())
    config = json.loads((run / "config.json").read_text())
    offline_rows = config["dataset_transitions"]

    # Exactly one transition per online step. The ring of 120 online rows overflowed: the oldest
    # online rows went, every offline row stayed.
    assert summary["replay"] == {"offline_rows": offline_rows, "online_rows": 120, "online_capacity": 120,
                                 "online_evicted": 130, "sampling": "uniform", "rows_per_update": 32}
    rows = online_rows(run)
    assert len(rows["observations"]) == 250
    # The stored online transitions chain: s' of one step is s of the next, except across the
    # episode boundary after the 200-step time limit, where the environment was reset.
    chained = np.all(rows["next_observations"][:-1] == rows["observations"][1:], axis=-1)
    assert chained[:199].all() and not chained[199] and chained[200:].all()
    # Truncation at the time limit is not termination: every mask stays 1 (no success in this run).
    assert np.all(rows["masks"] == 1.0) and np.all(rows["rewards"] <= 0)

    # Both phases are logged, and the evaluations bracket the online phase.
    assert [r["step"] for r in read_jsonl(run / "train.jsonl")] == [40]
    assert [r["step"] for r in read_jsonl(run / "online.jsonl")] == [90, 140, 190, 240, 290]
    assert [r["online_rows"] for r in read_jsonl(run / "online.jsonl")] == [50, 100, 120, 120, 120]
    assert read_jsonl(run / "online.jsonl")[-1]["buffer_rows"] == offline_rows + 120
    episodes = read_jsonl(run / "episodes.jsonl")
    assert [(r["step"], r["episode_length"], r["success"]) for r in episodes] == [(240, 200, 0.0)]
    assert [e["step"] for e in summary["evaluations"]] == [40, 165, 290]
    assert summary["offline_score"] == 0.0 and summary["online_score"] == 0.0 and summary["score"] == 0.0
    assert summary["online_steps_per_s"] > 0 and summary["online_episodes"] == 1
    assert load_run(run)[1] == 290  # the last checkpoint closes the online phase


class CrashingEnv:
    """The training environment of a run that dies (like a kill) inside its `crash_at`-th step."""

    def __init__(self, env, crash_at: int) -> None:
        self.env, self.crash_at, self.steps = env, crash_at, 0

    def reset(self, **kwargs):
        return self.env.reset(**kwargs)

    def step(self, action):
        self.steps += 1
        if self.steps == self.crash_at:
            raise KeyboardInterrupt("simulated kill")
        return self.env.step(action)


def test_killed_online_run_resumes_identically(reference_run, dataset_dir, tmp_path, monkeypatch):
    reference = reference_run

    make_env = online.make_eval_env
    monkeypatch.setattr(online, "make_eval_env", lambda task, *args: CrashingEnv(make_env(task, *args), crash_at=231))
    with pytest.raises(KeyboardInterrupt):
        train(cube_config(dataset_dir, tmp_path, run_name="killed"))
    killed = tmp_path / "killed"
    before_kill = {s: read_jsonl(killed / f"{s}.jsonl") for s in ("online", "episodes", "eval")}
    # Killed after online step 230: the last checkpoint is at 180, mid-episode; the rows logged at
    # 200 (online metrics) and 200 (an episode end) came after it.
    assert [r["step"] for r in before_kill["online"]] == [90, 140, 190, 240]
    assert [r["step"] for r in before_kill["episodes"]] == [240]

    monkeypatch.setattr(online, "make_eval_env", make_env)
    train(cube_config(dataset_dir, tmp_path, run_name="killed"))

    ref_rows, resumed_rows = online_rows(reference), online_rows(killed)
    for key in KEYS:
        assert np.array_equal(ref_rows[key], resumed_rows[key]), key
    ref_agent, ref_step, _ = load_run(reference)
    agent, step, _ = load_run(killed)
    assert step == ref_step == 290
    same = jax.tree_util.tree_map(lambda a, b: bool(np.array_equal(a, b)), to_state_dict(ref_agent),
                                  to_state_dict(agent))
    assert all(jax.tree_util.tree_leaves(same))  # parameters, optimizer state and the agent's rng
    ref_summary = json.loads((reference / "summary.json").read_text())
    summary = json.loads((killed / "summary.json").read_text())
    assert summary["replay"] == ref_summary["replay"]
    assert summary["evaluations"] == ref_summary["evaluations"]

    # Nothing logged before the kill is lost or repeated; the resumed run fills in the rest.
    for stream, rows in before_kill.items():
        after = read_jsonl(killed / f"{stream}.jsonl")
        assert after[: len(rows)] == rows
        assert [r["step"] for r in after] == [r["step"] for r in read_jsonl(reference / f"{stream}.jsonl")]
    ref_online = read_jsonl(reference / "online.jsonl")
    for ours, theirs in zip(read_jsonl(killed / "online.jsonl"), ref_online):
        assert ours["critic_loss"] == pytest.approx(theirs["critic_loss"], rel=1e-5)  # same window averages


def test_online_updates_learn_from_the_new_transitions(reference_run, dataset_dir, tmp_path):
    """Too small to improve success: two 101-step oracle episodes, 32-unit networks and a few hundred
    steps never reach the cube's goal, so there is no success to improve towards (the short run in
    the closing report is that check). What this size does show is that the online phase learns
    from what it collects: on the online transitions, the critic's TD error after the online phase
    is far below that of the same agent trained offline for as many updates (measured: 0.014 vs 1.47)."""
    run = reference_run
    offline_only = train(cube_config(dataset_dir, tmp_path, eval_episodes=0, steps=290, online_steps=0,
                                     checkpoint_interval=290, run_name="offline-only"))
    rows = {k: jax.numpy.asarray(v) for k, v in online_rows(run).items()}
    key = jax.random.PRNGKey(0)

    def td_error(run_dir):
        agent, step, _ = load_run(run_dir)
        assert step == 290
        return float(agent.critic_loss(agent.critic.params, rows, key)[0])

    assert td_error(run) < 0.25 * td_error(offline_only)


def test_rlpd_runs_online_only_with_balanced_batches(dataset_dir, tmp_path, capsys):
    tiny = ["--actor-hidden-dims", "32,32", "--critic-hidden-dims", "32,32", "--batch-size", "16", "--utd-ratio", "3",
            "--num-critics", "4"]
    common = ["train", "--task", "scene-play-singletask-v0", "--setting", "offline-to-online", "--agent", "rlpd",
              "--dataset-dir", str(dataset_dir), "--dataset-episodes", "2", "--online-steps", "60",
              "--log-interval", "30", "--eval-interval", "60", "--eval-episodes", "1", "--output-dir", str(tmp_path),
              "--run-name", "rlpd", "--no-progress", *tiny]
    assert main(common + ["--steps", "100"]) == 2
    assert "without offline pre-training" in capsys.readouterr().err
    assert main(common) == 0
    assert "offline score 0.0 -> online score 0.0 (0 offline, 60 online steps)" in capsys.readouterr().out
    run = tmp_path / "rlpd"
    summary = json.loads((run / "summary.json").read_text())
    assert summary["steps"] == 0 and summary["online_steps"] == 60
    assert summary["replay"]["sampling"] == "balanced" and summary["replay"]["rows_per_update"] == 48
    assert [e["step"] for e in summary["evaluations"]] == [0, 60]  # the initial policy, then the trained one
    assert not (run / "train.jsonl").exists()
    assert [r["step"] for r in read_jsonl(run / "online.jsonl")] == [30, 60]
    agent, step, resolved = load_run(run)
    assert resolved["agent"]["discount"] == 0.99  # from the task table
    # One update per environment step: utd_ratio critic steps, one actor and temperature step.
    assert int(agent.critic.step) == 3 * 60 and int(agent.actor.step) == 60 and int(agent.temperature.step) == 60
    assert float(jax.numpy.exp(agent.temperature.params["log_temperature"])) < 1.0  # auto-tuned down


def test_every_offline_to_online_task_resolves_its_settings():
    codrift_cls, rlpd_cls = get_agent("codrift"), get_agent("rlpd")
    tasks = list_tasks(setting="offline-to-online")
    assert len(tasks) == 15
    for task in tasks:
        config = online.resolve_schedule(TrainConfig(task=task.name, setting=task.setting), task, codrift_cls)
        assert (config.steps, config.online_steps) == (1_000_000, 1_000_000)
        agent_config = resolve_agent_config(codrift_cls, task, 5, {})
        assert agent_config.discount == task.discount and agent_config.q_agg == task.q_agg
        rlpd = online.resolve_schedule(TrainConfig(task=task.name, setting=task.setting), task, rlpd_cls)
        assert (rlpd.steps, rlpd.online_steps) == (0, 1_000_000)
    offline_only = get_task(CUBE)
    with pytest.raises(ValueError, match="nothing to train"):
        online.resolve_schedule(TrainConfig(task=CUBE, steps=0), offline_only, codrift_cls)
    with pytest.raises(ValueError, match="evicted before they are saved"):
        online.resolve_schedule(TrainConfig(task=CUBE, online_steps=1000, online_capacity=10, checkpoint_interval=100),
                                offline_only, codrift_cls)


def test_sigkilled_online_run_resumes_identically(reference_run, dataset_dir, tmp_path):
    """A real kill (SIGKILL: no clean-up, files possibly half written) somewhere after the first
    online checkpoint; wherever it lands, the resumed run ends exactly where the reference did."""
    import os
    import signal
    import subprocess
    import sys
    import time

    config = cube_config(dataset_dir, tmp_path, run_name="sigkilled")
    script = ("import json, sys; from codrift.config import TrainConfig; from codrift.train import train; "
              "train(TrainConfig.from_dict(json.loads(sys.argv[1])))")
    env = {**os.environ, "JAX_COMPILATION_CACHE_DIR": jax.config.jax_compilation_cache_dir,
           "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0", "JAX_PERSISTENT_CACHE_MIN_ENTRY_SIZE_BYTES": "0"}
    process = subprocess.Popen([sys.executable, "-c", script, json.dumps(config.to_dict())], env=env,
                               stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    online_log = tmp_path / "sigkilled" / "online.jsonl"
    deadline = time.time() + 240
    while time.time() < deadline and process.poll() is None:
        if any(row["step"] >= 190 for row in read_jsonl(online_log)) if online_log.exists() else False:
            break  # past the first online checkpoint (step 100), well before the end (step 290)
        time.sleep(0.05)
    assert process.poll() is None, "the run ended before it could be killed"
    process.send_signal(signal.SIGKILL)
    process.wait()
    before_kill = read_jsonl(online_log)

    train(config)
    run = tmp_path / "sigkilled"
    for key, ref in online_rows(reference_run).items():
        assert np.array_equal(online_rows(run)[key], ref), key
    same = jax.tree_util.tree_map(lambda a, b: bool(np.array_equal(a, b)), to_state_dict(load_run(reference_run)[0]),
                                  to_state_dict(load_run(run)[0]))
    assert all(jax.tree_util.tree_leaves(same))
    after = read_jsonl(online_log)
    assert after[: len(before_kill)] == before_kill
    assert [r["step"] for r in after] == [r["step"] for r in read_jsonl(reference_run / "online.jsonl")]


def test_online_phases_that_cannot_run_are_refused_at_start_up():
    from codrift.agents import get_agent
    from codrift.config import TrainConfig
    from codrift.online import resolve_schedule
    from codrift.tasks import get_task

    cube = get_task("cube-single-play-singletask-task2-v0")
    with pytest.raises(ValueError, match="next action"):
        resolve_schedule(TrainConfig(agent_name="rebrac", steps=10, online_steps=10), cube, get_agent("rebrac"))
    pixel = get_task("visual-cube-single-play-singletask-task1-v0")
    with pytest.raises(ValueError, match="state observations only"):
        resolve_schedule(TrainConfig(steps=10, online_steps=10), pixel, get_agent("codrift"))
    assert resolve_schedule(TrainConfig(agent_name="rebrac", steps=10), cube, get_agent("rebrac")).online_steps == 0
