"""The slow check that GDQN learns (`make test-slow`): a run on the middle layout alone."""

from __future__ import annotations

import numpy as np
import pytest

from gdqn_jax.agents.gdqn import TrainConfig
from gdqn_jax.runner import RunSpec, train_run

pytestmark = pytest.mark.slow


def test_gdqn_learns_to_score_from_the_middle_layout(tmp_path):
    # Every episode starts from the middle layout (-5, 0): the spawn box collapsed to one point.
    middle = (("spawn_x_hi", -5.0), ("spawn_x_lo", -5.0), ("spawn_y_hi", 0.0), ("spawn_y_lo", 0.0))
    config = TrainConfig(total_steps=40_000, chunk_steps=10_000, buffer_size=50_000,
                         num_eval_layouts=16, env_overrides=middle)
    spec = RunSpec(config, points=[{"epsilon_warmup": 5_000.0}], seeds=[0])
    rows = train_run(spec, tmp_path, progress=False)["rows"]
    first, last = rows[0], rows[-1]
    # Untrained, the greedy policy never strikes; trained, it scores from the middle layout
    # with a return above 450 (a top-speed head-on strike in ~30 steps is worth ~530).
    assert float(first["eval_middle_strike"]) == 0.0
    assert float(last["eval_middle_goal"]) == 1.0
    assert float(last["eval_middle_return"]) > 450.0
    assert np.isfinite(float(last["mean_q"]))
