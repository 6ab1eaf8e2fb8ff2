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


# What a stand-alone policy must not run: the env's impact model, its flight of the puck after a
# strike, its rewards (the target point is geometry, not a reward), and the aimed teacher's aim
# search: {module: its functions}.
MODEL = {"env/physics.py": {"impact", "first_contact", "fly", "fly_1d", "goal_crossing"},
         "env/rewards.py": {"speed_term", "crossing_distance", "accuracy_term", "path_ok",
                            "is_goal", "strike_reward", "step_reward"},
         "teachers/aimed.py": {"aim", "_robust_scores", "_aim_score"}}


def _model_calls(fn, obs) -> set[tuple[str, str]]:
    """(module, function) of every call into MODEL that traced fn's program holds: read from
    each equation's source (the Python stack that made it), nested programs included."""
    found = set()

    def walk(jaxpr):
        for eqn in jaxpr.eqns:
            traceback = eqn.source_info.traceback
            for frame in (traceback.frames if traceback is not None else ()):
                module = frame.file_name.replace("\\", "/").rpartition("gdqn_jax/")[2]
                if frame.function_name in MODEL.get(module, ()):
                    found.add((module, frame.function_name))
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
    assert _model_calls(pol.act, obs) == set()
    assert _model_calls(lambda o: pol.q_fn(pol.params, o), obs) == set()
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
    assert _model_calls(ctl.act, obs) == set()
    # the run's aim network is the one its settings asked for: 16 wide, and read as the
    # mirror-symmetric network (aim_symmetric=1 recorded and flown). Any weights read that way
    # are symmetric by construction, so what is checked is that the setting reaches the
    # controller: the plain reading of these weights is another, unsymmetric aim, and the
    # controller the run plays flies the symmetric one
    aim_w = pol.params["params"]["aim"]
    assert learned_aim.aim_hidden(aim_w) == (16, 16, 16)
    assert pol.config.network.aim_symmetric
    pucks = jax.random.uniform(jax.random.key(3), (64, 2), minval=jnp.float32([-11.0, -4.5]),
                               maxval=jnp.float32([-1.5, 4.5]))
    plain = learned_aim.fitted_aim(aim_w, pucks, pol.env_params, symmetric=False)
    mirrored = learned_aim.fitted_aim(aim_w, pucks * jnp.float32([1, -1]), pol.env_params,
                                      symmetric=False)
    assert not np.allclose(mirrored, -plain, atol=1e-3)
    obs = jnp.zeros((64, 8)).at[:, 4].set(pucks[:, 0]).at[:, 6].set(pucks[:, 1])
    acts = {sym: np.asarray(jax.jit(jax.vmap(learned_aim.aim_controller(
        pol.params, pol.env_params, symmetric=sym)))(obs)) for sym in (False, True)}
    np.testing.assert_array_equal(np.asarray(jax.jit(jax.vmap(ctl.act))(obs)), acts[True])
    assert not np.array_equal(acts[True], acts[False])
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


def test_the_line_features_hold_no_model():
    from gdqn_jax.agents.features import make_features

    params = gdqn_jax.make()[1]
    assert _model_calls(make_features("line", params), jnp.zeros(8, jnp.float32)) == set()
    assert ("teachers/aimed.py", "aim") in _model_calls(make_features("aim", params),
                                                        jnp.zeros(8, jnp.float32))


def test_the_model_check_sees_the_impact_flight_reward_and_search_in_the_teacher():
    # the check's positive control: the aimed teacher as a policy of the observation runs all
    # four; the paper's teacher (head for the puck) none of them
    params = gdqn_jax.make()[1]
    obs = jnp.zeros(8, jnp.float32).at[4].set(-8.0)
    teacher = lambda o: aimed.aimed_teacher_action(aimed.state_from_obs(o), params, 100.0)
    calls = _model_calls(teacher, obs)
    assert {("env/physics.py", "impact"), ("env/physics.py", "fly_1d"),
            ("teachers/aimed.py", "aim")} <= calls
    assert any(module == "env/rewards.py" for module, _ in calls)
    from gdqn_jax.teachers import teacher_for

    paper = teacher_for(gdqn_jax.make()[0])
    assert _model_calls(lambda o: paper(aimed.state_from_obs(o), params), obs) == set()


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
    assert _model_calls(learned_aim.refined_controller(w, params), obs) == set()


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
