"""lr_end: the learning rate falls linearly in env steps, from its value to lr_end times it at
the run's last step; lr_end = 1 is the paper's constant rate (the frozen one-table reference
keeps its bits)."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from gdqn_jax.agents.gdqn import TrainConfig, make_hparams, make_train
from gdqn_jax.env import StrikeEnv, make_params

CFG = TrainConfig.from_settings(total_steps=120, chunk_steps=60, buffer_size=240, batch_size=8,
                                hidden=(8,),
                  learning_starts=40, num_eval_layouts=2)


@pytest.mark.parametrize("lr_end", [1.0, 0.25])
def test_the_rate_after_a_chunk_is_the_linear_schedules(lr_end):
    trainer = make_train(CFG, StrikeEnv(), make_params("paper"))
    hp = make_hparams("gdqn", learning_rate=1e-3, lr_end=lr_end)
    chunk = jax.jit(trainer.run_chunk)
    ts = trainer.init(jax.random.key(0), hp)
    for done in (60, 120):
        ts, _ = chunk(ts, hp)
        # the last update of the chunk was taken at env step done - 1, before its step counted
        want = np.float32(1e-3) * np.float32(1.0 + (lr_end - 1.0) * np.float32((done - 1) / 120))
        got = np.asarray(ts.opt_state.hyperparams["learning_rate"])
        np.testing.assert_allclose(got, want, rtol=1e-6)
        if lr_end == 1.0:
            assert got == np.float32(1e-3)  # exactly the constant rate


@pytest.mark.parametrize("bad", [-0.1, 1.5])
def test_an_lr_end_outside_0_1_is_refused_by_name(bad):
    with pytest.raises(ValueError, match=r"lr_end.*a fraction of the rate must lie in \[0, 1\]"):
        make_hparams("gdqn", lr_end=bad)
