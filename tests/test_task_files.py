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


def _teachers_against_the_oracle(data):
    # The teachers' plans are candidates of the file (`keep_teachers`). A teacher is a closed
    # loop whose discrete choices can flip with a float's last bits (another processor, another
    # thread count, this suite's -O0 emitters), so an episode may differ from the one kept; its
    # mean may not.
    best = np.array([e["best_return"] for e in data["episodes"]])
    for name, (_, returns) in episodes.teacher_plans(data).items():
        assert returns.mean() <= best.mean(), name
        assert np.mean(returns <= best + 1e-3) >= 0.9, name


@pytest.mark.integration  # two teachers over 16 episodes of each randomized file: ~40 s
@pytest.mark.parametrize("split", ["validation", "eval"])
def test_no_teacher_is_above_the_randomized_oracle_on_its_first_episodes(split):
    data = episodes.shipped_episodes("paper", "randomized", split)
    _teachers_against_the_oracle({**data, "episodes": data["episodes"][:16]})


@pytest.mark.slow  # two teachers over every shipped episode: 45 s under make test-slow
@pytest.mark.parametrize("task, split", SHIPPED, ids=[f"{t}-{s}" for t, s in SHIPPED])
def test_no_teacher_is_above_a_shipped_task_oracle(task, split):
    _teachers_against_the_oracle(episodes.shipped_episodes("paper", task, split))


def _entry(name, ret, x=0.0):
    return {"name": name, "puck_xy": [x, 0.0], "puck_vel": [0.0, 0.0], "world": {"gain": 1.0},
            "best_return": ret, "goal": ret > 100}


def test_keep_better_takes_each_episodes_better_plan_and_refuses_other_draws():
    new = {"settings": {}, "summary": {"teacher_mean_return": 1.0},
           "episodes": [_entry("a", 300.0), _entry("b", 50.0)]}
    old = {"episodes": [_entry("a", 200.0), _entry("b", 250.0)]}
    out = episodes.keep_better(new, old)
    assert [e["best_return"] for e in out["episodes"]] == [300.0, 250.0]
    assert out["settings"]["kept"] == 1
    assert out["summary"]["mean_return"] == 275.0 and out["summary"]["goal_rate"] == 1.0
    with pytest.raises(ValueError, match="episode b: the files' draws differ"):
        episodes.keep_better(new, {"episodes": [_entry("a", 1.0), _entry("b", 1.0, x=1.0)]})
    with pytest.raises(ValueError, match="different episodes"):
        episodes.keep_better(new, {"episodes": [_entry("a", 1.0)]})
