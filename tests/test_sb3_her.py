"""A real client of the goal env's Gymnasium face: Stable-Baselines3's DQN with its
HerReplayBuffer, unchanged, for 20k steps (experiments/sb3_her.py). Slow, and only where the
bench extra (stable-baselines3, torch) is installed."""

from __future__ import annotations

import importlib.util
import re
import sys
from pathlib import Path

import pytest

pytest.importorskip("stable_baselines3")


@pytest.mark.slow
def test_sb3_dqn_with_her_trains_20k_steps_on_the_goal_env(capsys):
    path = Path(__file__).parents[1] / "experiments" / "sb3_her.py"
    spec = importlib.util.spec_from_file_location("sb3_her", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["sb3_her"] = module
    spec.loader.exec_module(module)
    assert module.main(["--steps", "20000"]) == 0
    out = capsys.readouterr().out
    steps = int(re.search(r"HerReplayBuffer: (\d+) steps", out).group(1))
    assert steps >= 20_000
