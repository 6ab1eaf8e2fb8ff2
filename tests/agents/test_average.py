"""The Polyak average of the Q-network's weights (LoopConfig.average_rate): off by default with
the learner unchanged, the recurrence by hand, the online network untouched by it, and the run
evaluating, checkpointing and shipping the average."""

from __future__ import annotations

import functools

import chex
import jax
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax import runs
from gdqn_jax.agents.gdqn import TrainConfig, make_hparams, make_train
from gdqn_jax.cli import main
from gdqn_jax.env.params import FIXED_NAMES, fixed_layouts
from gdqn_jax.policy import load_policy, play

# 100 env steps of one table, learning from step 100: exactly one gradient step per chunk.
ONE_UPDATE = dict(total_steps=200, chunk_steps=100, buffer_size=500, batch_size=16,
                  hidden=(16, 16), learning_starts=100, num_eval_layouts=8)


@functools.lru_cache(maxsize=2)
def _chunk(rate: float):
    env, params = gdqn_jax.make()
    trainer = make_train(TrainConfig.from_settings(**ONE_UPDATE, average_rate=rate), env, params)
    hp = make_hparams("gdqn")
    ts0 = jax.jit(trainer.init)(jax.random.key(4), hp)
    ts1, _ = jax.jit(trainer.run_chunk)(ts0, hp)
    return ts0, ts1


def test_off_by_default_the_learner_keeps_no_average():
    assert TrainConfig().loop.average_rate == 0.0
    _, ts = _chunk(0.0)
    assert ts.learner.average is None and ts.policy_params is ts.params


def test_one_update_moves_the_average_by_the_rate_and_leaves_the_online_network():
    ts0, ts1 = _chunk(0.25)
    plain0, plain1 = _chunk(0.0)
    assert int(ts1.updates) == 1
    chex.assert_trees_all_equal(ts0.learner.average, ts0.params)  # it starts at the init
    # a_1 = a_0 + 0.25 (p_1 - a_0), a_0 = p_0
    want = jax.tree.map(lambda p0, p1: 0.75 * p0 + 0.25 * p1, ts0.params, ts1.params)
    chex.assert_trees_all_close(ts1.learner.average, want, rtol=1e-6, atol=1e-7)
    chex.assert_trees_all_close(ts1.params, plain1.params, rtol=1e-6, atol=1e-7)
    assert ts1.policy_params is ts1.learner.average
    moved = [np.abs(np.asarray(a) - np.asarray(p)).max() for a, p in
             zip(jax.tree.leaves(ts1.learner.average), jax.tree.leaves(ts1.params), strict=True)]
    assert max(moved) > 0.0  # the average lags the online weights


@pytest.mark.integration
def test_the_run_evaluates_and_ships_the_average(tmp_path):
    out = tmp_path / "avg"
    tiny = ["--set", "chunk_steps=50", "--set", "buffer_size=100", "--set", "batch_size=8",
            "--set", "hidden=8", "--set", "learning_starts=32", "--set", "num_eval_layouts=2",
            "--no-progress", "--no-gif", "--no-plot"]
    assert main(["train", "--total-steps", "100", "--out", str(out), "--set",
                 "average_rate=0.5", *tiny]) == 0
    state, meta = runs.read_state(out)
    average, online = state["learner"]["average"], state["learner"]["params"]
    pol = load_policy(out)
    for got, want in zip(jax.tree.leaves(pol.params), jax.tree.leaves(average), strict=True):
        np.testing.assert_array_equal(np.asarray(got), np.asarray(want)[0])  # [seeds] axis
    assert any(not np.array_equal(np.asarray(a), np.asarray(o)) for a, o in
               zip(jax.tree.leaves(average), jax.tree.leaves(online), strict=True))
    # the metrics rows are the average's: its greedy episodes give them again
    row = [r for r in runs.read_csv(out / "metrics.csv") if int(r["env_steps"]) == 100][0]
    for name in FIXED_NAMES:
        played = play(pol, fixed_layouts("paper")[name])
        assert float(row[f"eval_{name}_return"]) == pytest.approx(float(played.ret), rel=1e-5)


@pytest.mark.parametrize("value", [-0.1, 1.5, "fast"])
def test_a_rate_outside_0_1_is_refused_by_name(value):
    with pytest.raises(ValueError, match=r"loop\.average_rate"):
        TrainConfig.from_settings(average_rate=value).validate()


def test_ddpg_keeps_no_average():
    with pytest.raises(ValueError, match=r"TrainConfig\.loop\.average_rate = 0\.5: DDPG"):
        TrainConfig.from_settings(algo="ddpg", average_rate=0.5).validate()
