"""Which module trains which algorithm. Each provides `make_train(config, env, env_params)`
returning a Trainer (init, run_chunk, policy, value, continuous), `make_hparams(algo, **kw)`
and `HPARAM_NAMES`; all share `TrainConfig` and the host-side runner."""

from __future__ import annotations

import importlib

ALGOS = {"gdqn": "gdqn_jax.agents.gdqn", "ddqn": "gdqn_jax.agents.gdqn",
         "ddpg": "gdqn_jax.agents.ddpg"}


def algo_module(algo: str):
    if algo not in ALGOS:
        raise ValueError(f"unknown algo {algo!r}; choose one of {sorted(ALGOS)}")
    return importlib.import_module(ALGOS[algo])
