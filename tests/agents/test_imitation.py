"""imitation=2: the teacher's action is stored for every step, whoever acted, and the margin
loss pulls the network towards it on every sampled row (the learner's own states included)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax.agents.gdqn import TrainConfig, make_hparams, make_train
from gdqn_jax.env import StrikeEnv, make_params
from gdqn_jax.teachers import teacher_action
from gdqn_jax.teachers.aimed import state_from_obs

ENV, PARAMS = StrikeEnv(), make_params("paper")
CFG = TrainConfig.from_settings(total_steps=120, chunk_steps=60, buffer_size=240, batch_size=8,
                                hidden=(8,),
                  learning_starts=40, num_eval_layouts=2, imitation=2)


def test_every_step_stores_the_teachers_action_in_its_state():
    trainer = make_train(CFG, ENV, PARAMS)
    hp = make_hparams("gdqn", eps_p=0.0)  # the learner acts on every step
    ts, _ = jax.jit(trainer.run_chunk)(trainer.init(jax.random.key(1), hp), hp)
    data = ts.buffer.data
    obs, teacher, action = (np.asarray(x[:60]) for x in (data.obs, data.teacher, data.action))
    expect = np.asarray(jax.vmap(lambda o: teacher_action(state_from_obs(o), PARAMS))(obs))
    np.testing.assert_array_equal(teacher, expect)
    assert (teacher != action).any()  # labels of states the teacher did not act in


@pytest.mark.same_bits  # two programs compared bit for bit: at -O1 (tests/conftest.py)
def test_a_zero_weight_is_the_plain_program_and_a_positive_one_is_not():
    plain = make_train(CFG.with_settings(imitation=0), ENV, PARAMS)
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


@pytest.mark.parametrize("bad", [3, -1, "always"])
def test_an_imitation_mode_out_of_range_is_refused_by_name(bad):
    with pytest.raises(ValueError,
                       match=r"TrainConfig.guidance.imitation = .*: must be 0 or 'off'"):
        CFG.with_settings(imitation=bad).validate()


def test_the_striker_option_set_resolves_to_the_studys_recipe():
    from gdqn_jax import cli

    args = cli.build_parser().parse_args(["train", "--hparams", "advice", "--set", "n_step=3"])
    spec = cli.spec_from_args(args)
    c = spec.config
    assert (c.guidance.teacher, c.guidance.imitation, c.network.features, c.loop.num_envs,
            c.loop.updates_per_step, c.network.hidden,
            c.guidance.aim_goal_bonus) == ("aimed", "every", "advice", 16, 4, (256, 256), 100.0)
    assert c.replay.n_step == 3  # --set applies on top of the set
    assert spec.points == [{"demo_weight": 10.0}] and spec.option_set == "advice"


def test_the_aimed_teachers_goal_bonus_reaches_the_guide():
    from gdqn_jax.agents.gdqn import make_guide
    from gdqn_jax.teachers import aimed

    # the puck at (-8, -2), where a goal bonus turns the aim (tests/agents/test_features.py)
    _, start = ENV.reset_at(PARAMS, jnp.asarray([-8.0, -2.0]))

    def rollout(policy):
        def body(state, _):
            a = policy(state)
            return ENV.step(None, state, a, PARAMS)[1], a
        return np.asarray(jax.jit(lambda s: jax.lax.scan(body, s, None, length=40)[1])(start))

    seqs = {}
    for bonus in (0.0, 100.0):
        cfg = CFG.with_settings(teacher="aimed", aim_goal_bonus=bonus).validate()
        guide = make_guide(cfg, ENV, PARAMS)
        seqs[bonus] = rollout(lambda s, g=guide: g.action(s, None))
        np.testing.assert_array_equal(
            seqs[bonus], rollout(lambda s, b=bonus: aimed.aimed_teacher_action(s, PARAMS, b)))
    assert (seqs[0.0] != seqs[100.0]).any()  # the two aims fly different run-ups


@pytest.mark.parametrize("bad", [-1.0, True])
def test_a_negative_goal_bonus_is_refused_by_name(bad):
    with pytest.raises(ValueError,
                       match=r"TrainConfig.guidance.aim_goal_bonus = .*: must be a non-neg"):
        CFG.with_settings(aim_goal_bonus=bad).validate()
