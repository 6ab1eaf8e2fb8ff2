"""A stand-alone striker: trained with a teacher's labels on every step, it acts at run time
on the observation alone: closed-form geometry of it and the plan of a learned aim
(`features=learned_aim`, the aim network fitted to the aimed teacher's aims when the run starts).
Its act function holds no aim search, read from the function itself, where the aimed teacher's
does; loaded and played, it gives the run's own evaluation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax import runs
from gdqn_jax.agents.config import TrainConfig
from gdqn_jax.cli import main
from gdqn_jax.oracle.results import shipped_oracle, validation_layouts
from gdqn_jax.policy import play
from gdqn_jax.teachers import aimed

try:
    from jax.extend.core import jaxprs_in_params
except ImportError:  # an older jax
    from jax.core import jaxprs_in_params

FIXED = gdqn_jax.fixed_layouts("paper")
# The paper's teacher labels the steps here (the aimed one's labels would cost a compile of its
# search, and the subject is the policy at run time).
SETS = ["teacher=paper", "imitation=every", "eps_p=0.5", "learning_rate=1e-3",
        "chunk_steps=100", "buffer_size=64", "batch_size=16", "learning_starts=32",
        "hidden=16,16", "num_eval_layouts=2", "max_steps_in_episode=40",
        "num_validation_layouts=2"]


def _search_shapes(fn, obs) -> set[tuple[int, ...]]:
    """The shapes in fn's jaxpr (nested ones included) that the aim search's candidate grids
    give: a value over the coarse or the fine angles."""
    sizes = {aimed.AIM_COARSE.size, aimed.AIM_FINE.size}
    found = set()

    def walk(jaxpr):
        for eqn in jaxpr.eqns:
            for v in (*eqn.invars, *eqn.outvars):
                shape = getattr(getattr(v, "aval", None), "shape", ())
                if sizes & set(shape):
                    found.add(tuple(shape))
            for sub in jaxprs_in_params(eqn.params):
                walk(sub)

    walk(jax.make_jaxpr(fn)(obs).jaxpr)
    return found


def _train(tmp_path, features, *extra):
    out = tmp_path / features
    assert main(["train", "--total-steps", "200", "--set", f"features={features}",
                 *[a for s in (*SETS, *extra) for a in ("--set", s)], "--no-progress",
                 "--no-gif", "--no-plot", "--out", str(out)]) == 0
    return out


@pytest.mark.integration
def test_a_learned_aim_run_acts_without_the_aim_search_and_replays_its_evaluation(
        tmp_path, monkeypatch):
    from gdqn_jax.agents import learned_aim

    # a small fit (the default: 16,384 pucks, 4,000 steps): the subject is the run folder
    monkeypatch.setattr(learned_aim, "FIT_BATCH", 16)
    out = _train(tmp_path, "learned_aim", "aim_search=modes", "aim_fit_pucks=64",
                 "aim_fit_steps=20", "aim_width=16", "aim_symmetric=1")
    # the aim network did not move in training: the learner's equals the target's (a copy of
    # the learner's taken at the start, after the fit, or at the last target update)
    learner = runs.read_state(out)[0]["learner"]
    same = jax.tree.map(np.array_equal, learner["params"]["params"]["aim"],
                        learner["target_params"]["params"]["aim"])
    assert all(jax.tree.leaves(same))
    assert not all(jax.tree.leaves(jax.tree.map(np.array_equal, learner["params"]["params"]["q"],
                                                learner["target_params"]["params"]["q"])))
    pol = gdqn_jax.load_policy(out)
    obs = jnp.zeros(8, jnp.float32)
    assert _search_shapes(pol.act, obs) == set()
    assert _search_shapes(lambda o: pol.q_fn(pol.params, o), obs) == set()
    row = runs.read_csv(out / "metrics.csv")[-1]
    for name in ("left", "middle", "right"):
        played = play(pol, FIXED[name])
        assert runs.format_value(np.float32(played.ret)) == row[f"eval_{name}_return"], name
        assert played.goal == bool(float(row[f"eval_{name}_goal"])), name
    # the validation curve: every chunk's row plays the first validation layouts too
    rows = runs.read_csv(out / "metrics.csv")
    assert all(r["eval_validation_return"] != "" for r in rows) and len(rows) == 3
    val = validation_layouts(pol.env_params, 2)
    rets = [play(pol, xy) for xy in val.values()]
    assert np.mean(np.float32([r.ret for r in rets])) == pytest.approx(
        float(row["eval_validation_return"]), rel=1e-6)
    assert np.mean([r.goal for r in rets]) == float(row["eval_validation_goal_rate"])
    assert row["optimality_validation"] == ""  # a 40-step cap: no shipped oracle holds for it
    # its aim network's controller (`play --controller`): the teacher's controller flying the
    # fitted aim, as a rollout of that controller gives it, with no search either
    from gdqn_jax.env.rollout import rollout
    from gdqn_jax.policy import controller_policy

    ctl = controller_policy(pol)
    assert _search_shapes(ctl.act, obs) == set()
    # the run's aim network is the one its settings asked for: 16 wide, mirror-symmetric
    aim_w = pol.params["params"]["aim"]
    assert learned_aim.aim_hidden(aim_w) == (16, 16, 16)
    pucks = jnp.float32([[-9.0, 2.5], [-4.0, -1.0]])
    np.testing.assert_array_equal(
        learned_aim.fitted_aim(aim_w, pucks * jnp.float32([1, -1]), pol.env_params,
                               symmetric=True),
        -learned_aim.fitted_aim(aim_w, pucks, pol.env_params, symmetric=True))
    fly = learned_aim.aim_controller(pol.params, pol.env_params, symmetric=True)
    want = jax.jit(lambda xy: rollout(pol.env, pol.env_params, xy, fly))(
        jnp.asarray(FIXED["left"], jnp.float32))
    assert play(ctl, FIXED["left"]).ret == pytest.approx(float(want.ret), rel=1e-6)


def test_the_validation_oracle_is_the_shipped_files_first_layouts():
    from gdqn_jax.agents.gdqn import TrainConfig
    from gdqn_jax.runner import default_oracle_validation, metric_columns

    data = shipped_oracle("paper", "validation")
    got = default_oracle_validation(TrainConfig.from_settings(num_validation_layouts=3))
    assert got["count"] == 3 and got["best_return"] == pytest.approx(
        np.mean([e["best_return"] for e in data["layouts"][:3]]))
    assert default_oracle_validation(TrainConfig()) is None
    assert default_oracle_validation(TrainConfig.from_settings(num_validation_layouts=65)) is None
    assert default_oracle_validation(TrainConfig.from_settings(
        num_validation_layouts=3, env_overrides=(("max_accel", 5.0),))) is None
    assert "optimality_validation" not in metric_columns(TrainConfig())
    config = TrainConfig.from_settings(num_validation_layouts=3)
    assert metric_columns(config)[-1] == "optimality_validation"


def test_the_line_features_hold_no_search():
    from gdqn_jax.agents.features import make_features

    params = gdqn_jax.make()[1]
    assert _search_shapes(make_features("line", params), jnp.zeros(8, jnp.float32)) == set()
    assert _search_shapes(make_features("aim", params), jnp.zeros(8, jnp.float32))


def test_the_search_check_sees_the_search_in_an_aim_policy():
    # the check's positive control: the aimed teacher as a policy of the observation
    params = gdqn_jax.make()[1]
    teacher = lambda o: aimed.aimed_teacher_action(aimed.state_from_obs(o), params, 100.0)
    assert _search_shapes(teacher, jnp.zeros(8, jnp.float32))


def test_the_refined_controller_holds_no_search():
    # `aim_refine`'s controller flies the two aim networks' aim: no search at run time
    from gdqn_jax.agents import learned_aim
    from gdqn_jax.agents.features import make_features

    params = gdqn_jax.make()[1]
    net = learned_aim.AimedQNetwork(features=make_features("learned_aim", params),
                                    env_params=params, hidden=(8,), refine=True)
    obs = jnp.zeros(8, jnp.float32)
    w = jax.jit(net.init)(jax.random.key(0), obs)
    assert set(w["params"]) == {"aim", "aim_offset", "q"}
    assert _search_shapes(learned_aim.refined_controller(w, params), obs) == set()


def test_a_run_that_ships_the_aim_controller_acts_and_is_scored_as_that_controller():
    """network.policy=aim_controller (the narrow_aim set): the trainer's policy, which the
    evaluations, the final table, play and load_policy use, is the teacher's controller flying
    the run's fitted aim, not the Q-network's argmax."""
    from gdqn_jax.agents import learned_aim
    from gdqn_jax.agents.common import make_env
    from gdqn_jax.agents.gdqn import make_hparams, make_train

    cfg = TrainConfig.from_settings(features="learned_aim", teacher="aimed", imitation="every",
                                    policy="aim_controller", aim_width=8, aim_fit_pucks=32,
                                    aim_fit_steps=2, hidden=(8,), total_steps=64,
                                    chunk_steps=64, buffer_size=64, batch_size=8,
                                    learning_starts=8, num_eval_layouts=2)
    env, params = make_env(cfg)
    hp = make_hparams("gdqn")
    shipped = make_train(cfg, env, params)
    greedy = make_train(cfg.with_settings(policy="greedy"), env, params)
    net = jax.jit(shipped.init)(jax.random.key(0), hp).params
    obs = jax.vmap(lambda k: env.reset(k, params)[0])(jax.random.split(jax.random.key(1), 64))
    got = jax.jit(jax.vmap(shipped.policy, (None, 0)))(net, obs)
    want = jax.jit(jax.vmap(learned_aim.aim_controller(net, params)))(obs)
    np.testing.assert_array_equal(got, want)
    assert not np.array_equal(got, jax.jit(jax.vmap(greedy.policy, (None, 0)))(net, obs))
    with pytest.raises(ValueError, match="TrainConfig.network.policy"):
        cfg.with_settings(features="raw").validate()
