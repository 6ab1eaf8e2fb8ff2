"""Which module trains which algorithm. Each provides `make_train(config, env, env_params)`
returning a Trainer (init, run_chunk, policy, value, continuous), `make_hparams(algo, **kw)`
and `HPARAM_NAMES`; all share `TrainConfig` and the host-side runner. `make_train` here builds
the trainer of a config with the data its guide reads passed in."""

from __future__ import annotations

import importlib

from gdqn_jax.oracle.results import shipped_oracle_plans

ALGOS = {"gdqn": "gdqn_jax.agents.gdqn", "ddqn": "gdqn_jax.agents.gdqn",
         "ddpg": "gdqn_jax.agents.ddpg"}


def algo_module(algo: str):
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; choose one of {sorted(ALGOS)}")
    return importlib.import_module(ALGOS[algo])


def make_train(config, env, env_params):
    """The trainer of `config` (`algo_module(config.algo).make_train`); a GDQN or DDQN run
    guided by the oracle (teacher='oracle') is given the shipped plans of its preset's fixed
    layouts."""
    module = algo_module(config.algo)
    if config.guidance.teacher == "oracle" and config.algo != "ddpg":
        return module.make_train(config, env, env_params,
                                 oracle_plans=shipped_oracle_plans(config.preset))
    return module.make_train(config, env, env_params)
