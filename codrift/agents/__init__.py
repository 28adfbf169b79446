"""Agent registry: `codrift train --agent NAME` picks one of these.

Every agent is one file with a frozen config dataclass (`config_class`) and a `flax.struct`
agent offering `create(seed, observation_shape, action_dim, config)`, jitted `update(batch) ->
(agent, info)`, `validation_metrics(batch, rng) -> info` and `sample_actions(observations, rng)`.
"""

from __future__ import annotations

import importlib

AGENTS: dict[str, str] = {
    "codrift": "codrift.agents.codrift:CoDriftAgent",
    "fql": "codrift.agents.fql:FQLAgent",
    "ifql": "codrift.agents.ifql:IFQLAgent",
    "rebrac": "codrift.agents.rebrac:ReBRACAgent",
    "iql": "codrift.agents.iql:IQLAgent",
    "bc": "codrift.agents.bc:BCAgent",
    "rlpd": "codrift.agents.rlpd:RLPDAgent",
}


def get_agent(name: str) -> type:
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; choose one of {', '.join(sorted(AGENTS))}")
    module, cls = AGENTS[name].split(":")
    return getattr(importlib.import_module(module), cls)
