"""The robustness curves' points and the task table, on small cases (no search)."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax import robustness
from gdqn_jax.env.params import make_params
from gdqn_jax.oracle import episodes


def test_a_point_pins_one_range_and_keeps_the_layouts():
    params = robustness.perturbed_params("gain", 0.8)
    assert float(params.gain_lo) == float(params.gain_hi) == pytest.approx(0.8)
    nominal = make_params("paper")
    assert params.replace(gain_lo=nominal.gain_lo, gain_hi=nominal.gain_hi) == nominal
    _, a = robustness.episodes("gain", 0.8, 4)
    _, b = robustness.episodes("puck_speed", 2.0, 4)
    np.testing.assert_array_equal(np.asarray(a.puck_pos), np.asarray(b.puck_pos))
    np.testing.assert_allclose(np.asarray(a.world.gain), 0.8, rtol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(np.asarray(b.puck_vel), axis=-1), 2.0, rtol=1e-5)
    # the task files' episodes start from the same layouts
    _, starts = episodes.task_episodes("moving", "paper", "eval", 4)
    np.testing.assert_array_equal(np.asarray(a.puck_pos), np.asarray(starts.puck_pos))


def test_curves_divide_by_the_oracle_of_each_point_and_noise_shares_the_nominal(monkeypatch):
    monkeypatch.setattr(robustness, "PERTURBATIONS", {"gain": ("gain", (1.0, 0.8)),
                                                      "pos_noise": ("pos_noise", (0.1,))})
    planned = []
    monkeypatch.setattr(robustness, "oracle_returns",
                        lambda name, size, num, preset="paper": planned.append((name, size))
                        or [100.0] * num)
    noop = lambda obs: jnp.int32(12)  # the mallet stays home: -0.5 a step for 150 steps
    monkeypatch.setattr(robustness, "_policy_maker",
                        lambda spec: ((lambda params: noop), False, False))
    # the teachers' own episodes: the second beats the search, and each episode's oracle is
    # the better of the two
    monkeypatch.setattr(robustness, "teachers_best",
                        lambda params, starts, preset="paper": np.array([-75.0, 130.0]))
    data = robustness.curves(["noop"], 2, oracle={"pos_noise=0.1": [50.0, 50.0]},
                             progress=False)
    assert planned == [("gain", 1.0), ("gain", 0.8)]  # the cached point is not searched again
    ratios = {(p["perturbation"], p["size"]): p["policies"]["noop"]["ratio"]
              for p in data["points"]}
    assert ratios[("gain", 1.0)] == pytest.approx(-75.0 / 115.0)
    assert ratios[("pos_noise", 0.1)] == pytest.approx(-75.0 / 90.0)
    assert data["oracle"]["gain=0.8"] == [100.0, 100.0]  # the cache holds the search's


def test_the_table_reads_as_markdown():
    rows = [{"task": "moving", "policy": "oracle", "episodes": 64, "return": 575.83,
             "ratio": 1.0, "goal_rate": 0.84}]
    text = robustness.table_markdown(rows)
    assert text.splitlines()[2] == "| moving | oracle | 64 | 575.8 | 1.000 | 0.84 |"
