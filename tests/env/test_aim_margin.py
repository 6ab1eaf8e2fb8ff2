"""The aimed search's margin (`aimed.aim(margin=...)`, TrainConfig.guidance.aim_margin): the
default is
the program it was, a margin is the window each candidate's worst score is taken over (by hand),
the features and the trainer's guide search with the run's margin, and a bad margin is refused
by name."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax import cli
from gdqn_jax.agents.common import TrainConfig
from gdqn_jax.agents.features import make_features
from gdqn_jax.env.state import state_at
from gdqn_jax.teachers import aimed

ENV, P = gdqn_jax.make()
# pucks where the default and the narrow margin choose different aims (and one more)
PUCKS = jnp.float32([[-9.81, 3.19], [-5.0, -4.0], [-12.0, 1.5]])
NARROW = 0.003  # rad: docs/notes/learning-study.md, round 8


def _aims(margin, search):
    return np.asarray(jax.jit(jax.vmap(
        lambda p: aimed.aim(p, P, 100.0, search, margin)))(PUCKS))


@pytest.mark.parametrize("search", aimed.AIM_SEARCHES)
def test_the_default_margin_given_is_the_program_without_one(search):
    np.testing.assert_array_equal(_aims(aimed.AIM_MARGIN, search), _aims(None, search))


def test_a_margin_is_the_window_of_each_candidates_worst_score_by_hand():
    # the fine pass's scores: 0.05-degree steps, so 0.003 rad is round(3.44) = 3 steps a side
    puck, spacing = PUCKS[0], aimed.AIM_FINE_STEP
    thetas = jnp.asarray(aimed.AIM_FINE) + 0.3
    raw = np.asarray(jax.jit(jax.vmap(lambda t: aimed._aim_score(puck, t, P, 100.0)))(thetas))
    for margin, half in ((NARROW, 3), (aimed.AIM_MARGIN, 14)):
        got = np.asarray(jax.jit(lambda th, m=margin: aimed._robust_scores(
            th, spacing, puck, P, 100.0, margin=m))(thetas))
        want = [raw[max(0, i - half):i + half + 1].min() for i in range(len(raw))]
        np.testing.assert_array_equal(got, np.float32(want))


def test_a_narrower_margin_moves_the_aim_and_the_features_and_guide_follow_it():
    default, narrow = _aims(None, "modes"), _aims(NARROW, "modes")
    assert (default != narrow).any()
    obs = jax.vmap(lambda p: ENV.observation(state_at(P, p)))(PUCKS)
    feats = jax.jit(make_features("aim", P, 100.0, "modes", NARROW))(obs)
    # the aim features' contact normal (columns 21-22) is the narrow search's
    np.testing.assert_allclose(np.asarray(feats[:, 21:23]),
                               np.stack([np.cos(narrow), np.sin(narrow)], 1), rtol=1e-6,
                               atol=1e-6)
    from gdqn_jax.agents.gdqn import make_guide

    cfg = TrainConfig.from_settings(teacher="aimed", aim_goal_bonus=100.0, aim_search="modes",
                                    aim_margin=NARROW)
    guide = make_guide(cfg, ENV, P)
    states = jax.vmap(lambda p: state_at(P, p))(PUCKS)
    got = jax.jit(jax.vmap(lambda s: guide.action(s, None, None)))(states)
    want = jax.jit(jax.vmap(lambda s, t: aimed.aimed_teacher_action(s, P, 100.0, t)))(
        states, jnp.asarray(narrow))
    np.testing.assert_array_equal(np.asarray(got), np.asarray(want))


@pytest.mark.parametrize("margin", [0.0, -0.01, True, "wide"])
def test_a_bad_margin_is_refused_by_name(margin):
    with pytest.raises(ValueError, match="aim margin"):
        aimed.check_margin(margin)
    with pytest.raises(ValueError, match="aim_margin"):
        TrainConfig.from_settings(aim_margin=margin).validate()


@pytest.mark.parametrize("value", ["0", "-1"])
def test_the_command_line_refuses_a_bad_margin_and_writes_nothing(tmp_path, capsys, value):
    out = tmp_path / "run"
    assert cli.main(["train", "--set", f"aim_margin={value}", "--out", str(out)]) == cli.EXIT_USAGE
    assert "aim_margin" in capsys.readouterr().err
    assert not out.exists()
