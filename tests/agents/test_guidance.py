"""Ways for the learner to lean on its teacher less: the Q-filter on the margin loss and a
fading imitation weight, by hand and through the trainer."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax import cli
from gdqn_jax.agents import losses, replay, schedules
from gdqn_jax.agents.gdqn import (
    TrainConfig,
    loss_fn,
    make_components,
    make_hparams,
    make_train,
)
from gdqn_jax.env import StrikeEnv, make_params

ENV, PARAMS = StrikeEnv(), make_params("paper")
CFG = TrainConfig(total_steps=120, chunk_steps=60, buffer_size=240, batch_size=8, hidden=(8,),
                  learning_starts=40, num_eval_layouts=2, imitation="every")


def test_the_q_filter_by_hand():
    # row 0: the critic values the teacher's action 2 at 5 over the learner's greedy 0 at 3: kept
    # row 1: the critic prefers the learner's greedy action (4 against 1): dropped
    # row 2: the teacher's action is the learner's greedy one: dropped
    q_critic = jnp.asarray([[3.0, 0.0, 5.0], [4.0, 0.0, 1.0], [0.0, 2.0, 1.0]])
    q_online = jnp.asarray([[9.0, 0.0, 1.0], [9.0, 0.0, 1.0], [0.0, 9.0, 1.0]])
    label = jnp.asarray([2, 2, 1])
    keep = jax.vmap(losses.q_filter)(q_critic, q_online, label)
    np.testing.assert_array_equal(keep, [1.0, 0.0, 0.0])


def _fake_q(params, obs):
    """A 'network' whose Q-values are a table indexed by the row's first input."""
    return params["q"][obs[..., 0].astype(jnp.int32)]


def test_only_the_filtered_rows_count_in_the_loss():
    c = make_components(dataclasses.replace(CFG, q_filter=True), ENV, PARAMS)
    c = c._replace(q_stored=_fake_q)
    c_off = make_components(dataclasses.replace(CFG, imitation="off"), ENV, PARAMS)
    c_off = c_off._replace(q_stored=_fake_q)
    online = {"q": jnp.asarray([[9.0, 0.0, 1.0], [9.0, 0.0, 1.0], [0.0, 9.0, 1.0]])}
    target = {"q": jnp.asarray([[3.0, 0.0, 5.0], [4.0, 0.0, 1.0], [0.0, 2.0, 1.0]])}
    obs = jnp.asarray([[0.0], [1.0], [2.0]])
    batch = replay.Transition(obs=obs, action=jnp.asarray([0, 0, 1]),
                              reward=jnp.zeros(3), next_obs=obs,
                              terminated=jnp.asarray([True, True, True]),
                              teacher=jnp.asarray([2, 2, 1]))
    hp = make_hparams("gdqn", demo_margin=0.5)
    with_filter = loss_fn(c, online, target, batch, 0.99, hp, jnp.float32(2.0))
    plain = loss_fn(c_off, online, target, batch.replace(teacher=None), 0.99, hp,
                    jnp.float32(2.0))
    # only row 0 counts: max_a [Q + 0.5 (a != 2)] - Q[2] = max(9.5, 0.5, 1) - 1 = 8.5, weight 2
    np.testing.assert_allclose(with_filter - plain, 2.0 * 8.5, rtol=1e-6)


@pytest.mark.parametrize("step, expect", [(0, 10.0), (25, 7.5), (50, 5.0), (100, 0.0),
                                          (150, 0.0)])
def test_the_fading_weight_at_chosen_steps(step, expect):
    np.testing.assert_allclose(schedules.fading_weight(step, 10.0, 100.0), expect, rtol=1e-6)


def test_no_fading_keeps_the_weight_exactly():
    assert schedules.fading_weight(10**6, 10.0, 0.0) == np.float32(10.0)


def _bits(x):
    return np.asarray(jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key)
                      else x)


def test_a_weight_faded_before_learning_starts_is_a_zero_weight_bit_for_bit():
    trainer = make_train(CFG, ENV, PARAMS)
    chunk = jax.jit(trainer.run_chunk)
    out = {}
    for name, weight, fade in (("zero", 0.0, 0.0), ("faded", 1.0, 1.0)):
        hp = make_hparams("gdqn", eps_p=0.5, demo_weight=weight, demo_fade_steps=fade)
        out[name] = chunk(trainer.init(jax.random.key(2), hp), hp)
    for a, b in zip(jax.tree.leaves(out["zero"]), jax.tree.leaves(out["faded"]), strict=True):
        np.testing.assert_array_equal(_bits(a), _bits(b))
    assert float(out["zero"][1].loss) > 0


def test_the_q_filter_runs_in_the_trainer_and_changes_the_updates():
    hp = make_hparams("gdqn", eps_p=0.5)
    outs = []
    for q_filter in (False, True):
        trainer = make_train(dataclasses.replace(CFG, q_filter=q_filter), ENV, PARAMS)
        ts, m = jax.jit(trainer.run_chunk)(trainer.init(jax.random.key(2), hp), hp)
        assert np.isfinite(float(m.loss)) and int(ts.updates) > 0
        outs.append(ts)
    diff = [not np.array_equal(a, b) for a, b in zip(jax.tree.leaves(outs[0].params),
                                                     jax.tree.leaves(outs[1].params), strict=True)]
    assert any(diff)


@pytest.mark.parametrize("sets, named", [
    (["imitation=every", "demo_fade_steps=-1"], "HParams.demo_fade_steps"),
    (["q_filter=1"], "TrainConfig.q_filter"),
    (["imitation=every", "q_filter=2"], "--set q_filter='2': must be 0 or 1"),
    (["imitation=always"], "TrainConfig.imitation"),
])
def test_a_bad_guidance_setting_exits_2_naming_it(tmp_path, capsys, sets, named):
    out = tmp_path / "run"
    argv = ["train", "--out", str(out)] + [x for s in sets for x in ("--set", s)]
    assert cli.main(argv) == 2
    assert named in capsys.readouterr().err
    assert not out.exists()
