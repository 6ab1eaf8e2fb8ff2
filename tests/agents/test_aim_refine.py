"""The refined learned aim (`aim_refine`): the flown returns it is fitted to, its pieces by hand,
an offset network that finds the side that pays, a puck where the searched aim's margin costs,
and the trainer's teacher flying the refined aim."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax import cli
from gdqn_jax.agents import learned_aim
from gdqn_jax.agents.gdqn import TrainConfig, make_hparams, make_train
from gdqn_jax.env import aimed
from gdqn_jax.env.params import make_params
from gdqn_jax.env.rollout import OnState, rollout
from gdqn_jax.env.state import state_from_obs
from gdqn_jax.env.strike import StrikeEnv

ENV, PARAMS = StrikeEnv(), make_params("paper")
# A validation layout (val_002) on which the searched aim's margin costs its strike most.
PUCK = jnp.float32([-9.80745792388916, 3.1907596588134766])


def test_the_window_min_and_the_interpolation_by_hand():
    r = jnp.float32([[9.0, 1.0, 3.0, 4.0, 4.0]])
    np.testing.assert_array_equal(learned_aim.window_min(r, 0), r)
    # each offset's worst within one grid step; the ends by what lies inside
    np.testing.assert_array_equal(learned_aim.window_min(r, 1), [[1.0, 1.0, 1.0, 3.0, 4.0]])
    grid = jnp.float32([-0.2, -0.1, 0.0, 0.1, 0.2])
    got = learned_aim.interpolated_return(jnp.repeat(r, 4, axis=0),
                                          jnp.float32([0.0, 0.05, -0.175, 0.5]), grid)
    # on a grid point; halfway from 3 to 4; a quarter of the way from 9 to 1; clipped to the end
    np.testing.assert_allclose(got, [3.0, 3.5, 7.0, 4.0], rtol=1e-6)


def test_a_refinement_offset_learns_the_side_that_pays(monkeypatch):
    # the flown returns replaced by a landscape whose best offset is +0.6 degrees for pucks
    # with y > 0 and -0.6 for y < 0: the fitted offset network must find each side
    best = np.deg2rad(0.6)

    def fake_returns(pucks, theta, offsets, params, goal_bonus=0.0):
        want = jnp.where(pucks[:, 1:2] > 0, best, -best)
        return 600.0 - 5e4 * (offsets[None, :] - want) ** 2

    monkeypatch.setattr(learned_aim, "flown_returns", fake_returns)
    monkeypatch.setattr(learned_aim, "REFINE_PUCKS", 512)
    monkeypatch.setattr(learned_aim, "REFINE_STEPS", 500)
    aim_w = learned_aim.AimNet().init(jax.random.key(0), jnp.zeros(2))["params"]
    off_w = learned_aim.OffsetNet().init(jax.random.key(1), jnp.zeros(2))["params"]
    fitted = jax.jit(lambda w: learned_aim.fit_offset(jax.random.key(2), w, aim_w, PARAMS))(off_w)
    pucks = jnp.float32([[-6.0, 3.0], [-9.0, 1.5], [-4.0, -2.0], [-8.0, -3.5]])
    x = learned_aim._scaled(pucks, PARAMS)
    got = np.rad2deg(np.asarray(learned_aim.OffsetNet().apply({"params": fitted}, x)))
    np.testing.assert_allclose(got, [0.6, 0.6, -0.6, -0.6], atol=0.15)


def test_the_flown_returns_are_the_rollouts_and_beat_the_searched_aim_where_its_margin_costs():
    # the refinement's grid, and one offset of 17 degrees that misses
    offsets = jnp.concatenate([jnp.asarray(learned_aim.REFINE_OFFSETS), jnp.float32([0.3])])

    @jax.jit  # one program
    def flown_and_played(theta):
        def played(t):
            teacher = OnState(lambda s: aimed.aimed_teacher_action(s, PARAMS, 100.0, t))
            out = rollout(ENV, PARAMS, PUCK, teacher)
            return out.ret, out.goal

        return (learned_aim.flown_returns(PUCK[None], theta[None], offsets, PARAMS)[0],
                learned_aim.flown_returns(PUCK[None], theta[None], offsets, PARAMS, 100.0)[0],
                *jax.vmap(played)(theta + offsets))

    theta = aimed.aim(PUCK, PARAMS, 100.0, "modes")
    flown, bonused, ret, goal = (np.asarray(x) for x in flown_and_played(theta))
    np.testing.assert_allclose(flown, ret, rtol=1e-6)
    np.testing.assert_allclose(bonused, ret + 100.0 * goal, rtol=1e-6)
    assert goal[centre := len(learned_aim.REFINE_OFFSETS) // 2] and not goal.all()  # and misses
    assert len(np.unique(flown)) > 5  # the aim matters
    best = float(np.max(learned_aim.window_min(jnp.asarray(flown[:-1]),
                                               learned_aim.REFINE_WINDOW)))
    assert best - flown[centre] > 10.0, (best, flown[centre])  # measured: about 50 of some 600


CFG = TrainConfig(total_steps=120, chunk_steps=60, buffer_size=240, batch_size=8, hidden=(8,),
                  learning_starts=8, num_envs=2, teacher="aimed", imitation="every",
                  demo_loss="ce", features="learned_aim", aim_search="modes",
                  aim_goal_bonus=100.0, aim_refine=True, num_eval_layouts=2)


@pytest.fixture
def no_fits(monkeypatch):
    # the subject is the trainer's use of the two networks, not their fits: the aim network
    # keeps its initial weights, and the flown returns are a landscape that asks for +0.6 deg
    def fake_returns(pucks, theta, offsets, params, goal_bonus=0.0):
        return 600.0 - 5e4 * (offsets[None, :] - np.deg2rad(0.6)) ** 2 + 0.0 * pucks[:, :1]

    monkeypatch.setattr(learned_aim, "fit_aim", lambda key, w, *args, **kwargs: w)
    monkeypatch.setattr(learned_aim, "flown_returns", fake_returns)
    for name, value in (("REFINE_PUCKS", 64), ("REFINE_STEPS", 50), ("FIT_BATCH", 16)):
        monkeypatch.setattr(learned_aim, name, value)


def test_the_trainers_teacher_flies_the_refined_aim(no_fits):
    hp = make_hparams("gdqn", eps_p=0.0, epsilon_warmup=0, epsilon_end=0.5)
    trainer = make_train(CFG, ENV, PARAMS)
    ts = jax.jit(trainer.init)(jax.random.key(3), hp)
    w, off = ts.params["params"]["aim"], ts.params["params"]["aim_offset"]

    def fitted(tables, offset=off):
        return learned_aim.fitted_aim(w, tables.env_state.puck_pos, PARAMS, offset)

    # (the same function in another program: equal to a few units in the last place)
    np.testing.assert_allclose(ts.tables.aim, fitted(ts.tables), rtol=1e-6)
    assert not np.array_equal(np.asarray(ts.tables.aim), np.asarray(fitted(ts.tables, None)))
    ts2, m = jax.jit(trainer.run_chunk)(ts, hp)
    assert int(m.episodes) >= 1  # new episodes began, each with its own refined aim
    np.testing.assert_allclose(ts2.tables.aim, fitted(ts2.tables), rtol=1e-6)
    # the aim and offset networks stay as fitted
    for a, b in zip(jax.tree.leaves((w, off)), jax.tree.leaves(
            (ts2.params["params"]["aim"], ts2.params["params"]["aim_offset"])), strict=True):
        np.testing.assert_array_equal(a, b)
    # every stored label is the controller's action towards its step's refined aim
    data = jax.tree.map(lambda x: np.asarray(x)[:60], ts2.buffer.data)
    theta = learned_aim.fitted_aim(w, jnp.stack([data.obs[:, 4], data.obs[:, 6]], -1), PARAMS,
                                   off)
    again = jax.jit(jax.vmap(lambda o, t: aimed.aimed_teacher_action(
        state_from_obs(o), PARAMS, 100.0, t)))(data.obs, theta)
    np.testing.assert_array_equal(data.teacher, again)


@pytest.mark.parametrize("sets", [
    ["aim_refine=1"],  # the paper's raw input
    ["aim_refine=1", "features=learned_aim", "teacher=paper"],
    ["aim_refine=2", "features=learned_aim", "teacher=aimed"],
])
def test_a_bad_refine_setting_exits_2_naming_it(tmp_path, capsys, sets):
    out = tmp_path / "run"
    argv = ["train", "--out", str(out)] + [x for s in sets for x in ("--set", s)]
    assert cli.main(argv) == 2
    assert "aim_refine" in capsys.readouterr().err
    assert not out.exists()
