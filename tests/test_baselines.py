"""The baseline agents (BC, IQL, ReBRAC, FQL, IFQL) on the known-answer problem of test_agent.py, and
each one end to end through `codrift train --agent NAME` on a generated cube-single dataset.

The problem: one-step episodes whose data holds a good action mode (reward 1) and a bad one (reward 0).
Value-based agents must choose the good mode; BC, which ignores rewards, must follow the data's
majority even when that is the bad mode.
"""

import dataclasses
import json

import jax
import numpy as np
import pytest

from codrift.agents import get_agent
from codrift.cli import main
from codrift.data.dataset import Dataset, next_actions_of
from test_agent import GOOD, bimodal_data, good_mode_share, train_agent
from test_end_to_end import TASK, dataset_dir  # noqa: F401  (the 2-episode generated cube-single fixture)

SMALL = dict(actor_hidden_dims=(64, 64), critic_hidden_dims=(64, 64), batch_size=64, learning_rate=1e-3)


def train_baseline(name: str, good_fraction: float = 0.5, **options):
    agent_cls = get_agent(name)
    known = {f.name for f in dataclasses.fields(agent_cls.config_class)}
    config = agent_cls.config_class(**{k: v for k, v in {**SMALL, **options}.items() if k in known})
    data = bimodal_data(good_fraction=good_fraction)
    data["next_actions"] = data["actions"]  # every transition is terminal, so only the shape matters
    agent, data, info = train_agent(config, steps=1000, agent_cls=agent_cls, data=data)
    assert all(np.isfinite(float(v)) for v in info.values()), info
    return agent, data


def distance_to_good(agent, data) -> float:
    actions = np.asarray(agent.sample_actions(data["observations"][:512], jax.random.PRNGKey(2)))
    return float(np.median(np.linalg.norm(actions - GOOD, axis=-1)))


def test_bc_follows_the_data_majority_not_the_reward():
    # A quarter of the data is the good mode: BC's Gaussian mean lands nearer the bad majority.
    agent, data = train_baseline("bc", good_fraction=0.25)
    assert good_mode_share(agent, data) < 0.1


def test_iql_picks_the_good_mode_even_when_the_data_favours_the_other():
    # AWR weights exp(beta (Q - V)) make the rare good actions dominate the actor's likelihood.
    agent, data = train_baseline("iql", good_fraction=0.25)
    assert good_mode_share(agent, data) > 0.9
    assert distance_to_good(agent, data) < 0.2  # on the mode itself: AWR only reweights data actions


def test_rebrac_picks_the_good_mode():
    agent, data = train_baseline("rebrac")
    assert good_mode_share(agent, data) > 0.9


def test_fql_picks_the_good_mode_and_its_alpha_can_hold_it_to_the_data():
    agent, data = train_baseline("fql", alpha=0.1)
    assert good_mode_share(agent, data) > 0.9
    # With a distillation weight so large that grad Q is negligible, the one-step policy copies the
    # flow, which reproduces both modes (FQL's Q gradient is local: it cannot pull bad-mode noise across).
    agent, data = train_baseline("fql", alpha=100.0)
    assert 0.25 < good_mode_share(agent, data) < 0.75


def test_ifql_picks_the_good_mode_on_the_data_support():
    # Best of 32 flow samples by Q: the flow covers both modes and Q ranks the good one first.
    agent, data = train_baseline("ifql")
    assert good_mode_share(agent, data) > 0.9
    assert distance_to_good(agent, data) < 0.35


def test_next_actions_follow_episodes():
    obs = np.arange(6, dtype=np.float32)[:, None]
    next_obs = obs + 1
    next_obs[2] = 99.0  # episode boundary after row 2: row 3 starts elsewhere
    actions = np.arange(6, dtype=np.float32)[:, None] * 10
    arrays = dict(observations=obs, next_observations=next_obs, actions=actions)
    for chunk_rows in (2, 4096):  # chunk borders must not hide or invent a boundary
        np.testing.assert_array_equal(next_actions_of(arrays, chunk_rows)[:, 0], [10, 20, 20, 40, 50, 50])
    plain = Dataset.from_arrays({**arrays, "rewards": np.zeros(6), "masks": np.ones(6)})
    assert "next_actions" not in plain.arrays  # derived only for the agents that use them
    full = plain.with_next_actions()
    np.testing.assert_array_equal(full.arrays["next_actions"], next_actions_of(arrays))
    with pytest.raises(ValueError, match="next_actions"):
        Dataset.from_arrays({**arrays, "rewards": np.zeros(6), "masks": np.ones(6), "next_actions": actions[:, :0]})


def test_invalid_baseline_configs_are_refused():
    with pytest.raises(ValueError, match="expectile"):
        get_agent("iql").config_class(expectile=1.0)
    with pytest.raises(ValueError, match="alpha_actor"):
        get_agent("rebrac").config_class(alpha_actor=-1.0)
    with pytest.raises(ValueError, match="q_agg"):
        get_agent("fql").config_class(q_agg="max")
    with pytest.raises(ValueError, match="num_candidates"):
        get_agent("ifql").config_class(num_candidates=0)


@pytest.mark.parametrize("name", ["bc", "iql", "rebrac", "fql", "ifql"])
def test_agent_trains_and_evaluates_end_to_end(name, dataset_dir, tmp_path, capsys):
    tiny = ["--actor-hidden-dims", "32,32", "--batch-size", "32"]
    if name != "bc":
        tiny += ["--critic-hidden-dims", "32,32"]
    args = ["train", "--agent", name, "--task", TASK, "--dataset-dir", str(dataset_dir), "--dataset-episodes", "2",
            "--steps", "100", "--log-interval", "50", "--eval-interval", "100", "--eval-episodes", "1",
            "--output-dir", str(tmp_path), "--run-name", "run", "--no-progress", *tiny]
    assert main(args) == 0
    run = tmp_path / "run"
    config = json.loads((run / "config.json").read_text())
    assert config["agent_name"] == name and config["agent"]["actor_hidden_dims"] == [32, 32]
    if name != "bc":
        assert config["agent"]["discount"] == 0.99 and config["agent"]["q_agg"] == "mean"  # the task table's
    if name == "fql":
        assert config["agent"]["alpha"] == 300.0  # FQL's published cube alpha, unchanged
    rows = [json.loads(line) for line in (run / "train.jsonl").read_text().splitlines()]
    assert [r["step"] for r in rows] == [50, 100]
    assert all(np.isfinite(v) for r in rows for v in r.values())
    summary = json.loads((run / "summary.json").read_text())
    assert summary["agent"] == name and [e["step"] for e in summary["evaluations"]] == [100]
    assert summary["evaluations"][0]["episodes"] == 1
    capsys.readouterr()
    assert main(["eval", str(run), "--episodes", "1"]) == 0  # the checkpoint restores into this agent
    assert '"checkpoint_step": 100' in capsys.readouterr().out
