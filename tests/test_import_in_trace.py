"""The aimed teacher's module may be imported for the first time (or reloaded) inside a trace:
nothing it builds at import may be a tracer that leaks into the next trace. A fresh
interpreter, so that this process's earlier traces do not hide it."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

# a fresh interpreter of its own: the integration tier (pyproject.toml)
pytestmark = pytest.mark.integration

SCRIPT = """
import importlib
import jax, jax.numpy as jnp
import gdqn_jax
from gdqn_jax.agents.features import make_features
from gdqn_jax.agents.gdqn import TrainConfig, make_hparams, make_train
from gdqn_jax.teachers import aimed
# The package imports the module with the env; run its body again inside a trace, as a user's
# first import there would (a jnp constant built at import then becomes a tracer).
jax.jit(lambda x: (importlib.reload(aimed), x)[1])(jnp.zeros(()))
env, params = gdqn_jax.make(max_steps_in_episode=8)
obs, _ = env.reset(jax.random.key(0), params)
feats = make_features("aim", params)
# two traces of the aim program (tracing is where a leaked tracer fails; no compile needed)
for _ in range(2):
    assert jax.make_jaxpr(feats)(obs).out_avals[0].shape == (28,)
cfg = TrainConfig.from_settings(features="aim", teacher="paper", total_steps=16, chunk_steps=16,
                                buffer_size=32, batch_size=4, learning_starts=8, hidden=(4,),
                                num_eval_layouts=1)
trainer = make_train(cfg, env, params)
hp = make_hparams("gdqn")
ts = jax.jit(trainer.init)(jax.random.key(1), hp)  # a trace and a run of the aim search
# then the chunk's trace, where a leaked tracer fails (lowered, not compiled: the run adds
# nothing to this check but seconds of compile)
lowered = jax.jit(trainer.run_chunk).lower(ts, hp)
assert lowered.out_info[0].env_steps.shape == ()
print("ok")
"""


def test_aim_programs_trace_again_after_a_first_import_inside_a_trace():
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    done = subprocess.run([sys.executable, "-c", SCRIPT], env=env, capture_output=True,
                          text=True, timeout=300, check=False)
    assert done.returncode == 0 and done.stdout.strip().endswith("ok"), done.stderr[-3000:]
