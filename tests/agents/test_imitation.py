"""imitation=2: the teacher's action is stored for every step, whoever acted, and the margin
loss pulls the network towards it on every sampled row (the learner's own states included)."""

from __future__ import annotations

import dataclasses

import jax
import numpy as np
import pytest

from gdqn_jax.agents.gdqn import TrainConfig, make_hparams, make_train
from gdqn_jax.env import StrikeEnv, make_params
from gdqn_jax.env.aimed import state_from_obs

ENV, PARAMS = StrikeEnv(), make_params("paper")
CFG = TrainConfig(total_steps=120, chunk_steps=60, buffer_size=240, batch_size=8, hidden=(8,),
                  learning_starts=40, num_eval_layouts=2, imitation=2)


def test_every_step_stores_the_teachers_action_in_its_state():
    trainer = make_train(CFG, ENV, PARAMS)
    hp = make_hparams("gdqn", eps_p=0.0)  # the learner acts on every step
    ts, _ = jax.jit(trainer.run_chunk)(trainer.init(jax.random.key(1), hp), hp)
    data = ts.buffer.data
    obs, teacher, action = (np.asarray(x[:60]) for x in (data.obs, data.teacher, data.action))
    expect = np.asarray(jax.vmap(lambda o: ENV.teacher_action(state_from_obs(o), PARAMS))(obs))
    np.testing.assert_array_equal(teacher, expect)
    assert (teacher != action).any()  # labels of states the teacher did not act in


def test_a_zero_weight_is_the_plain_program_and_a_positive_one_is_not():
    plain = make_train(dataclasses.replace(CFG, imitation=0), ENV, PARAMS)
    every = make_train(CFG, ENV, PARAMS)
    out = {}
    for name, trainer, weight in (("plain", plain, 1.0), ("zero", every, 0.0),
                                  ("every", every, 1.0)):
        hp = make_hparams("gdqn", eps_p=0.5, demo_weight=weight)
        ts, m = jax.jit(trainer.run_chunk)(trainer.init(jax.random.key(2), hp), hp)
        out[name] = (ts, float(m.loss))
    # the same transitions are drawn: with lambda = 0 the loss and the parameters are the plain
    # program's, bit for bit
    assert out["zero"][1] == out["plain"][1]
    for a, b in zip(jax.tree.leaves(out["zero"][0].params), jax.tree.leaves(out["plain"][0].params),
                    strict=True):
        np.testing.assert_array_equal(a, b)
    assert out["every"][1] > out["plain"][1]  # the margin term adds a non-negative loss


@pytest.mark.parametrize("bad", [3, -1])
def test_an_imitation_mode_out_of_range_is_refused_by_name(bad):
    with pytest.raises(ValueError, match=r"TrainConfig.imitation = .*: must be 0 \(off\)"):
        dataclasses.replace(CFG, imitation=bad).validate()


def test_the_striker_option_set_resolves_to_the_studys_recipe():
    from gdqn_jax import cli

    args = cli.build_parser().parse_args(["train", "--hparams", "striker", "--set", "n_step=3"])
    spec = cli.spec_from_args(args)
    c = spec.config
    assert (c.teacher, c.imitation, c.features, c.num_envs, c.updates_per_step, c.hidden) == (
        "aimed", 2, "aim", 16, 4, (256, 256))
    assert c.n_step == 3  # --set applies on top of the set
    assert spec.points == [{"demo_weight": 10.0}] and spec.option_set == "striker"
