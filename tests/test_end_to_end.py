import json

import numpy as np
import pytest

from codrift.cli import main
from codrift.data.generate import generate_dataset
from codrift.data.ogbench_data import generated_dataset_dir

TASK = "cube-single-play-singletask-task2-v0"
TINY = ["--actor-hidden-dims", "32,32", "--critic-hidden-dims", "32,32", "--batch-size", "32", "--num-samples", "4"]


@pytest.fixture(scope="module")
def dataset_dir(tmp_path_factory):
    root = tmp_path_factory.mktemp("data")
    # Cached exactly where `--dataset-episodes 2` looks, so training finds it instead of generating.
    generate_dataset("cube-single-play-v0", generated_dataset_dir(root, "cube-single-play-v0", 2, 0),
                     num_episodes=2, episode_steps=101, show_progress=False)
    return root


def test_train_writes_every_output_and_eval_reloads(dataset_dir, tmp_path, capsys):
    args = ["train", "--task", TASK, "--dataset-dir", str(dataset_dir), "--dataset-episodes", "2",
            "--steps", "300", "--log-interval", "100", "--eval-interval", "150", "--eval-episodes", "1",
            "--checkpoint-interval", "150", "--output-dir", str(tmp_path), "--run-name", "run", "--no-progress",
            "--alpha", "7.5", *TINY]
    assert main(args) == 0
    run = tmp_path / "run"
    for name in ("config.json", "train.jsonl", "train.csv", "val.jsonl", "eval.jsonl", "eval.csv", "summary.json"):
        assert (run / name).is_file(), name
    assert list((run / "tensorboard").glob("events.out.tfevents.*"))
    assert sorted(p.name for p in (run / "checkpoints").iterdir() if p.name.isdigit()) == ["150", "300"]

    config = json.loads((run / "config.json").read_text())
    assert config["agent"]["alpha"] == 7.5  # explicit option beats the task table
    assert config["agent"]["discount"] == 0.99 and config["agent"]["q_agg"] == "mean"  # from the table
    assert config["agent"]["actor_hidden_dims"] == [32, 32]
    assert config["train"]["steps"] == 300 and config["action_dim"] == 5

    train_rows = [json.loads(line) for line in (run / "train.jsonl").read_text().splitlines()]
    assert [r["step"] for r in train_rows] == [100, 200, 300]
    assert all(np.isfinite(r["critic_loss"]) and r["steps_per_s"] > 0 for r in train_rows)
    summary = json.loads((run / "summary.json").read_text())
    assert [e["step"] for e in summary["evaluations"]] == [150, 300]
    assert summary["score"] == pytest.approx(100 * np.mean([e["success"] for e in summary["evaluations"]]))
    assert summary["evaluations"][0]["episode_length"] == 200  # cube-single's time limit, no success

    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "1", "--step", "150"]) == 0
    out = capsys.readouterr().out
    assert '"checkpoint_step": 150' in out
    assert (run / "eval-step150-seed0.json").is_file()


def test_resume_continues_from_the_last_checkpoint(dataset_dir, tmp_path, capsys):
    common = ["train", "--task", TASK, "--dataset-dir", str(dataset_dir), "--dataset-episodes", "2",
              "--log-interval", "100", "--eval-episodes", "0", "--checkpoint-interval", "100",
              "--output-dir", str(tmp_path), "--run-name", "run", "--no-progress", *TINY]
    assert main(common + ["--steps", "200"]) == 0
    assert main(common + ["--steps", "300"]) == 0
    assert main(common + ["--steps", "300"]) == 0  # already finished: nothing to train, still a summary
    steps = [json.loads(line)["step"] for line in (tmp_path / "run" / "train.jsonl").read_text().splitlines()]
    assert steps == [100, 200, 300]
    # Continuing the same directory with other agent settings would mix two runs: refused.
    assert main(common + ["--steps", "400", "--alpha", "3"]) == 2
    assert "other settings (alpha" in capsys.readouterr().err
    assert json.loads((tmp_path / "run" / "summary.json").read_text())["steps"] == 300


def test_rows_logged_past_the_last_checkpoint_are_replaced_on_resume(dataset_dir, tmp_path):
    import shutil

    common = ["train", "--task", TASK, "--dataset-dir", str(dataset_dir), "--dataset-episodes", "2",
              "--log-interval", "100", "--eval-episodes", "0", "--checkpoint-interval", "100", "--steps", "300",
              "--output-dir", str(tmp_path), "--run-name", "run", "--no-progress", *TINY]
    assert main(common) == 0
    run = tmp_path / "run"
    # As if the run had been killed after logging step 300 but before its checkpoint was written.
    shutil.rmtree(run / "checkpoints" / "300")
    assert main(common) == 0
    for stream in ("train", "val"):
        steps = [json.loads(line)["step"] for line in (run / f"{stream}.jsonl").read_text().splitlines()]
        assert steps == [100, 200, 300], stream
        csv_rows = (run / f"{stream}.csv").read_text().splitlines()
        assert len(csv_rows) == 4 and csv_rows[0].startswith("step,")


def test_bad_input_gives_a_clear_error(tmp_path, capsys):
    assert main(["train", "--task", "cube-single-play-singletask-task7-v0", "--output-dir", str(tmp_path)]) == 2
    assert "unknown task" in capsys.readouterr().err
    assert main(["train", "--task", TASK, "--lam", "2", "--dataset-dir", str(tmp_path), "--dataset-episodes", "1",
                 "--output-dir", str(tmp_path), "--no-progress"]) == 2
    assert "lam must lie in [0, 1]" in capsys.readouterr().err
    assert main(["eval", str(tmp_path / "nothing")]) == 2
    assert "not a codrift run directory" in capsys.readouterr().err
