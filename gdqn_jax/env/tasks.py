"""The task family by name: today's stationary strike, a moving puck, and a randomized world.

A task is a set of `EnvParams` overrides per preset (the draws of docs/tasks.md); a user's own
overrides apply on top. Each task has a Gymnasium id (`TASK_IDS`) and a `--task` spelling.

    params = task_params("moving")                      # the paper preset, puck speed U[0, 3]
    params = task_params("randomized", "si", gain_hi=1.1)

- `strike`: today's task, unchanged: the puck at rest, the world the model (AirHockeyStrike-v0).
- `moving`: the puck's initial speed U[0, 3] units/s with any heading (si: U[0, 0.5] m/s, the
  Robot Air Hockey Challenge's hit task); nominal dynamics.
- `randomized`: the moving puck, and per episode a motor gain U[0.8, 1.2], a command delay of 0
  or 1 step, a mallet-puck restitution U[0.8, 0.99] (si: the same fractions of its 0.8) and
  noise on the observed puck position of sd U[0, 0.1] units (si: U[0, 0.005] m, the same
  fraction of the table).
"""

from __future__ import annotations

from typing import Any

from gdqn_jax.env.params import EnvParams, make_params

TASKS: dict[str, dict[str, dict[str, float]]] = {
    "strike": {"paper": {}, "si": {}},
    "moving": {
        "paper": dict(puck_speed_lo=0.0, puck_speed_hi=3.0),
        "si": dict(puck_speed_lo=0.0, puck_speed_hi=0.5),
    },
    "randomized": {
        "paper": dict(puck_speed_lo=0.0, puck_speed_hi=3.0, gain_lo=0.8, gain_hi=1.2,
                      delay_lo=0, delay_hi=1, restitution_lo=0.8, restitution_hi=0.99,
                      pos_noise_lo=0.0, pos_noise_hi=0.1),
        "si": dict(puck_speed_lo=0.0, puck_speed_hi=0.5, gain_lo=0.8, gain_hi=1.2,
                   delay_lo=0, delay_hi=1, restitution_lo=0.8 * 0.8 / 0.99, restitution_hi=0.8,
                   pos_noise_lo=0.0, pos_noise_hi=0.005),
    },
}

# The Gymnasium id of each task (registered under the gdqn_jax/ namespace).
TASK_IDS = {
    "strike": "AirHockeyStrike-v0",
    "moving": "AirHockeyStrikeMoving-v0",
    "randomized": "AirHockeyStrikeRandomized-v0",
}


def task_overrides(task: str, preset: str = "paper") -> dict[str, float]:
    """The EnvParams overrides of a named task on a preset; ValueError naming an unknown one."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; choose one of {sorted(TASKS)}")
    if preset not in TASKS[task]:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(TASKS[task])}")
    return dict(TASKS[task][preset])


def task_params(task: str = "strike", preset: str = "paper", **overrides: Any) -> EnvParams:
    """The params of a named task on a preset, with `overrides` on top (validated)."""
    return make_params(preset, **{**task_overrides(task, preset), **overrides})


def is_stationary(params: EnvParams) -> bool:
    """Whether the params' episodes are today's task: the puck at rest in the model's world
    (read on the host: every range at its nominal value, no speed, delay or noise)."""
    v = lambda name: float(getattr(params, name))
    return (v("puck_speed_hi") == 0.0 and v("gain_lo") == v("gain_hi") == 1.0
            and v("restitution_lo") == v("restitution_hi") == v("restitution")
            and v("delay_hi") == 0.0 and v("pos_noise_hi") == 0.0 and v("vel_noise_hi") == 0.0)


def task_of_id(env_id: str) -> str:
    """The task whose Gymnasium id is `env_id` (with or without the gdqn_jax/ namespace)."""
    bare = env_id.removeprefix("gdqn_jax/")
    for task, name in TASK_IDS.items():
        if name == bare:
            return task
    raise ValueError(f"unknown env {env_id!r}; available: {sorted(TASK_IDS.values())}")
