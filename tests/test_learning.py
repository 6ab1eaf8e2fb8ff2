"""The slow check that GDQN learns (`make test-slow`): a run on the middle layout alone."""

from __future__ import annotations

import numpy as np
import pytest

from gdqn_jax.agents.gdqn import TrainConfig
from gdqn_jax.runner import RunSpec, train_run

pytestmark = pytest.mark.slow


def test_gdqn_learns_a_hard_strike_from_the_middle_layout(tmp_path):
    # Every episode starts from the middle layout (-5, 0): the spawn box collapsed to one point.
    middle = (("spawn_x_hi", -5.0), ("spawn_x_lo", -5.0), ("spawn_y_hi", 0.0), ("spawn_y_lo", 0.0))
    config = TrainConfig(total_steps=60_000, chunk_steps=5_000, buffer_size=50_000,
                         num_eval_layouts=16, env_overrides=middle)
    spec = RunSpec(config, points=[{"epsilon_warmup": 5_000.0}], seeds=[0, 1])
    rows = train_run(spec, tmp_path, progress=False)["rows"]
    first = [r for r in rows if int(r["env_steps"]) == 0]
    last = [r for r in rows if int(r["env_steps"]) == config.total_steps]
    # Untrained, the greedy policy of both seeds runs into a wall without striking (return < 0).
    assert all(float(r["eval_middle_strike"]) == 0.0 for r in first)
    # Trained, both strike the puck within 30 steps, hard: a return above 380 needs a puck speed
    # of at least ~17 towards the goal (r_c = 50, V^2 >= 300, minus the time penalty).
    assert all(float(r["eval_middle_strike"]) == 1.0 for r in last)
    assert all(float(r["eval_middle_steps"]) <= 30 for r in last)
    assert np.mean([float(r["eval_middle_return"]) for r in last]) > 380.0
