"""The slow checks that GDQN learns (`make test-slow`): the middle layout alone, the left one
guided by the oracle's plans, the advice and stand-alone recipes on random layouts, and the beyond
recipe's controller."""

from __future__ import annotations

import numpy as np
import pytest

from gdqn_jax.agents.gdqn import TrainConfig
from gdqn_jax.runner import RunSpec, train_run

pytestmark = pytest.mark.slow


def test_gdqn_learns_a_hard_strike_from_the_middle_layout(tmp_path):
    # Every episode starts from the middle layout (-5, 0): the spawn box collapsed to one point.
    middle = (("spawn_x_hi", -5.0), ("spawn_x_lo", -5.0), ("spawn_y_hi", 0.0), ("spawn_y_lo", 0.0))
    config = TrainConfig.from_settings(total_steps=60_000, chunk_steps=5_000, buffer_size=50_000,
                                       num_eval_layouts=16, env_overrides=middle)
    spec = RunSpec(config, points=[{"epsilon_warmup": 5_000.0}], seeds=[0, 1])
    rows = train_run(spec, tmp_path, progress=False)["rows"]
    first = [r for r in rows if int(r["env_steps"]) == 0]
    last = [r for r in rows if int(r["env_steps"]) == config.loop.total_steps]
    # Untrained, the greedy policy of both seeds runs into a wall without striking (return < 0).
    assert all(float(r["eval_middle_strike"]) == 0.0 for r in first)
    # Trained, both strike the puck within 30 steps, hard: a return above 380 needs a puck speed
    # of at least ~17 towards the goal (r_c = 50, V^2 >= 300, minus the time penalty).
    assert all(float(r["eval_middle_strike"]) == 1.0 for r in last)
    assert all(float(r["eval_middle_steps"]) <= 30 for r in last)
    assert np.mean([float(r["eval_middle_return"]) for r in last]) > 380.0


def test_guided_by_the_oracle_plans_gdqn_learns_the_aimed_swing_on_the_left_layout(tmp_path):
    """The single-layout check: with the oracle's plans as the guide (teacher="oracle"),
    16 tables, 5-step targets and 4 updates per step, the greedy policy finds the oracle's slow
    swing (a strike after 45+ steps) and scores goals from the left layout, which the paper's
    teacher never shows it (with that teacher the same run stays at the 29-31-step strike).
    About 3 minutes on one core."""
    left = (("spawn_x_hi", -5.0), ("spawn_x_lo", -5.0), ("spawn_y_hi", -4.0), ("spawn_y_lo", -4.0))
    config = TrainConfig.from_settings(total_steps=1_280_000, chunk_steps=160_000,
                                       num_eval_layouts=16,
                         env_overrides=left, teacher="oracle", num_envs=16, n_step=5,
                         updates_per_step=4)
    spec = RunSpec(config, points=[{}], seeds=[0])
    rows = train_run(spec, tmp_path, progress=False)["rows"][1:]
    late = rows[len(rows) // 2:]
    # a goal from the left layout in the second half of the run (the oracle's 643.2 is one)
    assert any(float(r["eval_left_goal"]) == 1.0 for r in late)
    # the swing, not the teacher's dash: late strikes take 45 steps or more
    assert np.median([float(r["eval_left_steps"]) for r in late]) >= 45
    # and they pay more than the paper's teacher (385.4 from this layout) in every late evaluation
    assert min(float(r["eval_left_return"]) for r in late) > 385.4


def test_the_striker_recipe_learns_the_aimed_strike_on_random_layouts(tmp_path):
    """The target on random layouts, at a seventh of `make train`'s length: the `striker`
    option set (the aimed teacher's advice as an input, its labels, 16 tables) reaches its
    teacher's level within 240k env steps (6,000 episodes); over 6 runs at this point
    (make train-seeds and a fresh make train) it stood at 0.959-0.978 of the oracle on the
    oracle's 64 random layouts, with goals from all of them and from every fixed layout.
    About 2 minutes on one core."""
    from gdqn_jax import cli

    args = cli.build_parser().parse_args(["train", "--hparams", "advice", "--total-steps",
                                          "240000", "--set", "chunk_steps=80000"])
    rows = train_run(cli.spec_from_args(args), tmp_path, progress=False)["rows"]
    first, last = rows[0], rows[-1]
    assert int(last["env_steps"]) == 240_000
    assert float(first["optimality_random"]) < 0.1  # untrained, it does not strike well
    assert float(last["optimality_random"]) >= 0.93  # make train's own target is 0.95
    # goals well above the return-maximising oracle's own rate (0.78): the teacher aims for them
    assert float(last["eval_oracle_set_goal_rate"]) >= 0.9
    assert all(float(last[f"eval_{name}_goal"]) == 1.0 for name in ("left", "middle", "right"))
    assert float(last["optimality_mean"]) >= 0.9


def test_the_standalone_recipe_learns_a_striker_that_needs_no_teacher(tmp_path):
    """`make train`'s recipe at a little over half its length: the `standalone` option set
    (the learned aim, DAgger alone) over 960k env steps, its rate falling over them. Its
    policy acts on the observation alone, and it is a good copy of its teacher already: seed 0
    measured 0.966 of the oracle (validation 0.965), goals from 91% of the 64 layouts and from
    each fixed one. 6 minutes on one core of the EPYC."""
    from gdqn_jax import cli

    args = cli.build_parser().parse_args(["train", "--hparams", "dagger", "--total-steps",
                                          "960000", "--set", "chunk_steps=80000"])
    rows = train_run(cli.spec_from_args(args), tmp_path, progress=False)["rows"]
    first, last = rows[0], rows[-1]
    assert int(last["env_steps"]) == 960_000
    assert float(first["optimality_random"]) < 0.2
    assert float(last["optimality_validation"]) >= 0.9  # make train's target is 0.95 at 1.76M
    assert float(last["optimality_random"]) >= 0.9
    assert float(last["eval_oracle_set_goal_rate"]) >= 0.8
    assert all(float(last[f"eval_{name}_goal"]) == 1.0 for name in ("left", "middle", "right"))


def test_the_beyond_recipe_flies_past_the_default_teacher(tmp_path):
    """`make train-beyond`: the `beyond` option set's one chunk fits the precise, symmetric aim
    network to the narrow teacher (aim_margin=0.003); the teacher's controller flying it, with
    no search, goes past the default teacher. Seed 0 measured 0.9879 of the evaluation oracle
    (the default teacher: 0.9773), goals from 98% of the layouts, each fixed layout above the
    default teacher's return. 4 min 38 s on one core of the EPYC."""
    import jax
    import jax.numpy as jnp

    import gdqn_jax
    from gdqn_jax import cli
    from gdqn_jax.agents import learned_aim
    from gdqn_jax.env.rollout import OnState, rollout
    from gdqn_jax.oracle.results import entries, shipped_oracle
    from gdqn_jax.policy import controller_policy
    from gdqn_jax.teachers import aimed

    args = cli.build_parser().parse_args(["train", "--hparams", "narrow_aim", "--total-steps",
                                          "80000", "--set", "chunk_steps=80000"])
    train_run(cli.spec_from_args(args), tmp_path, progress=False)
    pol = gdqn_jax.load_policy(tmp_path)
    env, params = pol.env, pol.env_params
    ctl = controller_policy(pol).act
    teacher = OnState(lambda s: aimed.aimed_teacher_action(s, params, 100.0))
    fly = lambda act: jax.jit(jax.vmap(lambda xy: rollout(env, params, xy, act)))

    oracle = entries(shipped_oracle("paper", "eval"))
    xy = jnp.float32([e["puck_xy"] for e in oracle.values()])
    best = np.float64([e["best_return"] for e in oracle.values()])
    out = fly(ctl)(xy)
    assert float(np.mean(out.ret)) / best.mean() >= 0.98  # the default teacher: 0.977
    assert float(np.mean(out.goal)) >= 0.95
    fixed = entries(shipped_oracle("paper", "fixed"))
    fxy = jnp.float32([fixed[n]["puck_xy"] for n in ("left", "middle", "right")])
    mine, base = fly(ctl)(fxy), fly(teacher)(fxy)
    assert bool(np.all(mine.goal)) and bool(np.all(mine.ret >= base.ret))
    assert learned_aim.aim_hidden(pol.params["params"]["aim"]) == (128, 128, 128)
