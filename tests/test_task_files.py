"""The shipped oracle files of the task family: each one's episodes are its split's draws, and
each plan replays to its best return."""

from __future__ import annotations

import numpy as np
import pytest

from gdqn_jax.oracle import episodes

SHIPPED = [(t, s) for t in ("moving", "randomized") for s in ("validation", "eval")]


@pytest.mark.parametrize("task, split", SHIPPED, ids=[f"{t}-{s}" for t, s in SHIPPED])
def test_a_shipped_task_file_holds_its_draws_and_its_plans_replay(task, split):
    data = episodes.shipped_episodes("paper", task, split)
    assert data is not None, episodes.data_path("paper", task, split)
    assert (data["task"], data["split"], data["preset"]) == (task, split, "paper")
    assert len(data["episodes"]) >= 64
    assert episodes.check_draws(data) == []
    best = np.array([e["best_return"] for e in data["episodes"]])
    # the same float32 sums on another processor may differ in their last bits
    np.testing.assert_allclose(episodes.replay(data), best, rtol=1e-4, atol=1e-3)
    # never worse than the paper's teacher, which is one of the search's candidates
    teacher = np.array([e["teacher_return"] for e in data["episodes"]])
    assert np.all(best >= teacher - 1e-3)


def test_a_damaged_task_file_is_refused_by_name(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{"format": 1, "episodes": [{"name": "eval_000"}]}')
    with pytest.raises(ValueError, match=r"episode 'eval_000' lacks \['actions'"):
        episodes.read_episodes(path)
    path.write_text('{"format": 2}')
    with pytest.raises(ValueError, match="not a task oracle file"):
        episodes.read_episodes(path)
