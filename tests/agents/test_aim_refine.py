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
from gdqn_jax.env.params import make_params
from gdqn_jax.env.rollout import OnState, rollout
from gdqn_jax.env.state import state_from_obs
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.teachers import aimed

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
    x = learned_aim.scaled_pucks(pucks, PARAMS)
    got = np.rad2deg(np.asarray(learned_aim.OffsetNet().apply({"params": fitted}, x)))
    np.testing.assert_allclose(got, [0.6, 0.6, -0.6, -0.6], atol=0.15)


@pytest.mark.integration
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


SETS = ["features=learned_aim", "teacher=aimed", "aim_search=modes", "aim_goal_bonus=100",
        "aim_refine=1", "imitation=every", "demo_loss=ce", "eps_p=0.5", "num_envs=2",
        "chunk_steps=120", "buffer_size=240", "batch_size=16", "learning_starts=32",
        "hidden=16,16", "num_eval_layouts=2", "max_steps_in_episode=60"]


@pytest.mark.integration
def test_a_refine_run_flies_the_refined_aim_and_plays_its_network_and_its_controller(
        no_fits, tmp_path, capsys):
    from gdqn_jax import runs
    from gdqn_jax.env.params import fixed_layouts
    from gdqn_jax.policy import controller_policy, load_policy, play
    from gdqn_jax.runner import RunSpec, build

    out = tmp_path / "run"
    assert cli.main(["train", "--total-steps", "240", *[a for s in SETS for a in ("--set", s)],
                     "--no-progress", "--no-gif", "--no-plot", "--out", str(out)]) == 0
    spec = RunSpec.from_json(runs.read_json(out / "config.json"))
    prog = build(spec)
    template = prog["init"](prog["keys"], prog["hparams"])  # (compiled by the run: cached)
    ts = jax.tree.map(lambda x: x[0], runs.load_checkpoint(out, template)[0])
    assert int(ts.episodes) >= 1  # episodes ended, and new ones began with their own aims
    nets = ts.params["params"]
    w, off = nets["aim"], nets["aim_offset"]

    def fitted(puck, offset=off):
        return learned_aim.fitted_aim(w, puck, PARAMS, offset)

    # each table's carried aim is the two networks' aim of its puck (the same function in
    # another program: equal to a few units in the last place), which the offset moved
    puck = ts.tables.env_state.puck_pos
    np.testing.assert_allclose(ts.tables.aim, fitted(puck), rtol=1e-6)
    assert not np.array_equal(np.asarray(ts.tables.aim), np.asarray(fitted(puck, None)))
    # both networks stay as fitted: the learner's equal the target's (copied at the start)
    for name in ("aim", "aim_offset"):
        same = jax.tree.map(np.array_equal, nets[name], ts.target_params["params"][name])
        assert all(jax.tree.leaves(same)), name
    # every stored label is the controller's action towards its step's refined aim
    data = jax.tree.map(np.asarray, ts.buffer.data)
    theta = fitted(jnp.stack([data.obs[:, 4], data.obs[:, 6]], -1))
    again = jax.jit(jax.vmap(lambda o, t: aimed.aimed_teacher_action(
        state_from_obs(o), PARAMS, 100.0, t)))(data.obs, theta)
    np.testing.assert_array_equal(data.teacher, again)
    assert data.guided.any() and (~data.guided).any()
    # loaded, the Q-network replays the run's evaluation; the controller flies the refined aim
    pol = load_policy(out)
    row = runs.read_csv(out / "metrics.csv")[-1]
    left = fixed_layouts("paper")["left"]
    assert runs.format_value(np.float32(play(pol, left).ret)) == row["eval_left_return"]
    flown = play(controller_policy(pol), left)
    capsys.readouterr()
    assert cli.main(["play", str(out), "--controller", "--layout", "left"]) == 0
    said = capsys.readouterr().out
    assert "the refined controller" in said and f"return {flown.ret:.4f}," in said


def test_the_controller_of_a_run_without_a_learned_aim_is_refused(tmp_path):
    from gdqn_jax.policy import controller_policy

    class Fake:  # only what controller_policy reads
        params = {"params": {"q": {}}}
        folder = tmp_path

    with pytest.raises(ValueError, match="not a features=learned_aim run"):
        controller_policy(Fake())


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
