"""Ways for the learner to lean on its teacher less: the Q-filter on the margin loss, a fading
imitation weight, the distillation phase and the jump start, by hand and through the trainer."""

from __future__ import annotations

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
CFG = TrainConfig.from_settings(total_steps=120, chunk_steps=60, buffer_size=240, batch_size=8,
                                hidden=(8,),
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
    c = make_components(CFG.with_settings(q_filter=True), ENV, PARAMS)
    c = c._replace(q_stored=_fake_q)
    c_off = make_components(CFG.with_settings(imitation="off"), ENV, PARAMS)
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


def test_the_distillation_phase_keeps_the_imitation_loss_alone():
    """distilling: the margin term of the loss by hand, and none of the TD term."""
    c = make_components(CFG, ENV, PARAMS)._replace(q_stored=_fake_q)
    online = {"q": jnp.asarray([[9.0, 0.0, 1.0], [9.0, 0.0, 1.0], [0.0, 9.0, 1.0]])}
    obs = jnp.asarray([[0.0], [1.0], [2.0]])
    batch = replay.Transition(obs=obs, action=jnp.asarray([0, 0, 1]),
                              reward=jnp.asarray([100.0, -50.0, 7.0]), next_obs=obs,
                              terminated=jnp.asarray([True, True, True]),
                              teacher=jnp.asarray([2, 2, 1]))
    hp = make_hparams("gdqn", demo_margin=0.5)
    distil = loss_fn(c, online, online, batch, 0.99, hp, jnp.float32(2.0), jnp.bool_(True))
    both = loss_fn(c, online, online, batch, 0.99, hp, jnp.float32(2.0), jnp.bool_(False))
    # margins: rows 0 and 1 max(9.5, 0.5, 1) - 1 = 8.5; row 2 (label 1, greedy 1) 0; mean 17/3
    np.testing.assert_allclose(distil, 2.0 * 17.0 / 3.0, rtol=1e-6)
    assert float(both) > float(distil) + 100  # the TD errors of 91, 59 and 2 join


def test_the_cross_entropy_imitation_loss_by_hand():
    """demo_loss=ce: -log softmax(Q)[label] on each labelled row, weighted as the margin is."""
    c = make_components(CFG.with_settings(demo_loss="ce"), ENV, PARAMS)
    c = c._replace(q_stored=_fake_q)
    online = {"q": jnp.asarray([[0.0, 0.0, np.log(2.0)], [0.0, 0.0, 0.0], [0.0, 9.0, 1.0]])}
    obs = jnp.asarray([[0.0], [1.0]])
    batch = replay.Transition(obs=obs, action=jnp.asarray([0, 0]), reward=jnp.zeros(2),
                              next_obs=obs, terminated=jnp.asarray([True, True]),
                              teacher=jnp.asarray([2, 1]))
    hp = make_hparams("gdqn")
    got = loss_fn(c, online, online, batch, 0.99, hp, jnp.float32(3.0), jnp.bool_(True))
    # row 0: softmax of (0, 0, log 2) gives the label 2 / 4; row 1: 1 / 3; mean, weight 3
    np.testing.assert_allclose(got, 3.0 * (np.log(2.0) + np.log(3.0)) / 2, rtol=1e-6)


def test_a_distillation_phase_learns_the_labels_and_ends_on_time():
    """Through the trainer: a phase longer than the run changes the updates (no TD term), and
    one that ends before the first update is no phase, bit for bit."""
    trainer = make_train(CFG, ENV, PARAMS)
    chunk = jax.jit(trainer.run_chunk)
    out = {}
    for steps in (0, 1, 10**6):
        hp = make_hparams("gdqn", eps_p=0.5, demo_weight=1.0, distill_steps=steps)
        out[steps] = chunk(trainer.init(jax.random.key(2), hp), hp)
    for a, b in zip(jax.tree.leaves(out[0]), jax.tree.leaves(out[1]),
                    strict=True):
        np.testing.assert_array_equal(_bits(a), _bits(b))
    assert any(not np.array_equal(a, b) for a, b in zip(
        jax.tree.leaves(out[0][0].params), jax.tree.leaves(out[10**6][0].params), strict=True))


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
        trainer = make_train(CFG.with_settings(q_filter=q_filter), ENV, PARAMS)
        ts, m = jax.jit(trainer.run_chunk)(trainer.init(jax.random.key(2), hp), hp)
        assert np.isfinite(float(m.loss)) and int(ts.updates) > 0
        outs.append(ts)
    diff = [not np.array_equal(a, b) for a, b in zip(jax.tree.leaves(outs[0].params),
                                                     jax.tree.leaves(outs[1].params), strict=True)]
    assert any(diff)


@pytest.mark.parametrize("sets, named", [
    (["imitation=every", "demo_fade_steps=-1"], "HParams.demo_fade_steps"),
    (["q_filter=1"], "TrainConfig.guidance.q_filter"),
    (["imitation=every", "q_filter=2"], "--set q_filter='2': must be 0 or 1"),
    (["imitation=always"], "TrainConfig.guidance.imitation"),
    (["jump_start=1", "jump_horizon=-1"], "HParams.jump_horizon"),
    (["jump_start=1", "jump_tolerance=2"], "HParams.jump_tolerance"),
    (["jump_start=3"], "--set jump_start='3': must be 0 or 1"),
    (["imitation=every", "distill_steps=-5"], "HParams.distill_steps"),
    (["distill_steps=1000"], "HParams.distill_steps: a distillation phase"),
    (["imitation=every", "demo_loss=hinge"], "TrainConfig.guidance.demo_loss"),
    (["teacher=aimed", "aim_search=fine"], "TrainConfig.guidance.aim_search"),
])
def test_a_bad_guidance_setting_exits_2_naming_it(tmp_path, capsys, sets, named):
    out = tmp_path / "run"
    argv = ["train", "--out", str(out)] + [x for s in sets for x in ("--set", s)]
    assert cli.main(argv) == 2
    assert named in capsys.readouterr().err
    assert not out.exists()


def _js(horizon, reference, total, count):
    from gdqn_jax.agents.gdqn import JumpStart

    return JumpStart(jnp.int32(horizon), jnp.float32(reference), jnp.float32(total),
                     jnp.int32(count))


def test_the_jump_start_rule_on_a_scripted_sequence_of_chunk_scores():
    from gdqn_jax.agents.gdqn import jump_update

    # (sum of the learner episodes' returns, their number) per chunk, tolerance 5%, step 5
    script = [(1000.0, 2), (960.0, 2), (800.0, 2), (0.0, 0), (470.0, 1), (2000.0, 4)]
    expect = [(60, 500.0),  # the first score is the reference; no shortening yet
              (55, 480.0),  # 480 >= 500 - 25: shorten, 480 is the new reference
              (55, 480.0),  # 400 < 480 - 24: hold
              (55, 480.0),  # no learner episode: nothing changes
              (50, 470.0),  # 470 >= 456: shorten
              (45, 500.0)]  # 500 >= 446.5: shorten
    js = _js(60, np.nan, 0.0, 0)
    for (total, count), (h, ref) in zip(script, expect, strict=True):
        js = jump_update(js.replace(total=jnp.float32(total), count=jnp.int32(count)), 5.0, 0.05)
        assert (int(js.horizon), float(js.reference)) == (h, ref)
        assert float(js.total) == 0.0 and int(js.count) == 0
    # the horizon stops at 0
    assert int(jump_update(_js(3, 100.0, 100.0, 1), 5.0, 0.05).horizon) == 0


JUMP = CFG.with_settings(jump_start=True, learning_starts=1000, buffer_size=1000,
                         total_steps=120)


@pytest.mark.parametrize("horizon", [0, 150])
def test_the_teacher_plays_the_jump_starts_first_steps(horizon):
    hp = make_hparams("gdqn", eps_p=0.0, jump_horizon=horizon, epsilon_warmup=0,
                      epsilon_end=0.5)
    jump = make_train(JUMP, ENV, PARAMS)
    plain = make_train(JUMP.with_settings(jump_start=False), ENV, PARAMS)
    data = {}
    for name, trainer in (("jump", jump), ("plain", plain)):
        ts, _ = jax.jit(trainer.run_chunk)(trainer.init(jax.random.key(4), hp), hp)
        data[name] = jax.tree.map(lambda x: np.asarray(x)[:60], ts.buffer.data)
    action, teacher = data["jump"].action, data["jump"].teacher
    if horizon:  # the whole episode is the teacher's: every stored action is its label
        np.testing.assert_array_equal(action, teacher)
        assert (data["plain"].action != data["plain"].teacher).any()
    else:  # no jump start: the learner's own transitions, as without the option
        np.testing.assert_array_equal(action, data["plain"].action)


def test_the_trainers_curriculum_takes_its_first_reference_from_the_learners_episodes():
    hp = make_hparams("gdqn", eps_p=0.0, jump_horizon=2, epsilon_warmup=0, epsilon_end=0.5)
    env, params = ENV, make_params("paper", max_steps_in_episode=10)
    trainer = make_train(JUMP, env, params)
    ts, m = jax.jit(trainer.run_chunk)(trainer.init(jax.random.key(5), hp), hp)
    assert int(m.episodes) >= 6  # 10-step episodes: every one a learner episode
    np.testing.assert_allclose(float(ts.jump.reference), float(m.train_return), rtol=1e-6)
    assert int(ts.jump.horizon) == 2  # the first chunk sets the reference only


def test_an_experiment_file_refuses_a_distillation_phase_without_imitation():
    # the same check as the command line's, where `make ablations` reads its runs
    from gdqn_jax.reproduce import parse_experiment

    bad = {"title": "t", "runs": [{"algo": "gdqn", "points": [{"distill_steps": 100}]}]}
    with pytest.raises(ValueError, match="HParams.distill_steps: a distillation phase"):
        parse_experiment(bad, "bad")
    ok = {"title": "t", "config": {"imitation": "every"},
          "runs": [{"algo": "gdqn", "points": [{"distill_steps": 100}]}]}
    assert parse_experiment(ok, "ok").runs[0].points == [{"distill_steps": 100}]
