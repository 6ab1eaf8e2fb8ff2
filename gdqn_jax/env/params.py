"""Every constant of the striking problem in one traced pytree, with the two presets.

`EnvParams` is a `flax.struct.dataclass` of arrays, so a batch of parameter sets vmaps like a
batch of layouts. Shapes that must be static (the 5x5 grid, the observation size) are not here.

Frame (both presets): origin at the table centre, x along the table from the agent's goal line
(x = x_min) to the opponent's (x = x_max), y across it. The agent's half is x < 0.
"""

from __future__ import annotations

import dataclasses
import types
from typing import Any

import jax.numpy as jnp
import numpy as np
from flax import struct

GRID_LEVELS = 5  # actions per axis; the grid is GRID_LEVELS**2 = 25 actions
NUM_ACTIONS = GRID_LEVELS * GRID_LEVELS
OBS_SIZE = 8
# The longest command delay an episode can draw: the queue of chosen-but-not-yet-applied
# commands in `EnvState` has this static length (a delay is traced, the queue's shape is not).
MAX_DELAY = 3


@struct.dataclass
class EnvParams:
    """Physics, geometry, reward weights and switches. All fields are arrays (traced).

    Units are the preset's: the authors' arbitrary units for `paper`, metres and seconds for `si`.
    """

    # geometry
    x_min: jnp.ndarray  # agent's goal line
    x_max: jnp.ndarray  # opponent's goal line
    y_max: jnp.ndarray  # side walls at y = +-y_max
    goal_half_width: jnp.ndarray  # opponent's goal mouth is |y| <= goal_half_width at x = x_max
    puck_radius: jnp.ndarray
    mallet_radius: jnp.ndarray
    # dynamics
    dt: jnp.ndarray  # the sampling time T
    max_speed: jnp.ndarray  # per axis (a component clip, not a norm)
    max_accel: jnp.ndarray  # per axis
    restitution: jnp.ndarray  # mallet-puck e
    wall_restitution: jnp.ndarray  # puck-wall e
    impact_model: jnp.ndarray  # 0: ideal driven impact (default); 1: the authors' e|v_m| n
    # episode
    max_steps_in_episode: jnp.ndarray  # time limit N, a truncation (gymnax's name)
    home_x: jnp.ndarray
    home_y: jnp.ndarray
    spawn_x_lo: jnp.ndarray
    spawn_x_hi: jnp.ndarray
    spawn_y_lo: jnp.ndarray
    spawn_y_hi: jnp.ndarray
    # reward R = r_c + sign(V) V^2 + r_d at a strike, minus r_time every step
    strike_bonus: jnp.ndarray  # r_c
    accuracy_scale: jnp.ndarray  # c
    accuracy_window: jnp.ndarray  # w
    accuracy_decay: jnp.ndarray  # d
    time_penalty: jnp.ndarray  # r_time
    target_y: jnp.ndarray  # x_g of the paper: the aimed point on the goal line (a y-coordinate)
    bank: jnp.ndarray  # 0: direct; +1 / -1: bank off the wall at y = +y_max / -y_max; 2: straight
    backward_strike_zero: jnp.ndarray  # 1: a strike with puck v_x <= 0 pays nothing (authors' code)
    # The task family (docs/tasks.md): what each episode draws at reset from its key, uniformly in
    # [lo, hi]. The fields above are the nominal model (what a teacher plans with); these are the
    # world. Every default range has zero width at the nominal value, so the defaults give the
    # stationary, exactly modelled task bit for bit.
    puck_speed_lo: jnp.ndarray  # the puck's initial speed; its heading is uniform on [0, 2 pi)
    puck_speed_hi: jnp.ndarray
    gain_lo: jnp.ndarray  # motor gain: the applied acceleration is gain * the clipped command
    gain_hi: jnp.ndarray
    restitution_lo: jnp.ndarray  # the world's mallet-puck e (`restitution` is the model's)
    restitution_hi: jnp.ndarray
    delay_lo: jnp.ndarray  # command delay in steps: the command applied at t was chosen at t - k
    delay_hi: jnp.ndarray
    pos_noise_lo: jnp.ndarray  # sd of the Gaussian noise on the observed puck position
    pos_noise_hi: jnp.ndarray
    vel_noise_lo: jnp.ndarray  # sd of the Gaussian noise on the observed puck velocity
    vel_noise_hi: jnp.ndarray

    @property
    def mallet_box(self):
        """(lo, hi) of the mallet centre before it touches a wall; the centre line is a wall."""
        lo = jnp.stack([self.x_min + self.mallet_radius, -self.y_max + self.mallet_radius])
        hi = jnp.stack([-self.mallet_radius, self.y_max - self.mallet_radius])
        return lo, hi

    @property
    def puck_box(self):
        """(lo, hi) of the puck centre on the table."""
        lo = jnp.stack([self.x_min + self.puck_radius, -self.y_max + self.puck_radius])
        hi = jnp.stack([self.x_max - self.puck_radius, self.y_max - self.puck_radius])
        return lo, hi

    @property
    def home(self):
        return jnp.stack([self.home_x, self.home_y])


_INT_FIELDS = {"max_steps_in_episode", "delay_lo", "delay_hi"}

# The task family's defaults, shared by both presets: nothing drawn, the nominal world.
# restitution_lo / restitution_hi follow the preset's `restitution` (see `make_params`).
_STATIONARY = dict(
    puck_speed_lo=0.0, puck_speed_hi=0.0, gain_lo=1.0, gain_hi=1.0, delay_lo=0, delay_hi=0,
    pos_noise_lo=0.0, pos_noise_hi=0.0, vel_noise_lo=0.0, vel_noise_hi=0.0,
)
# The pairs [lo, hi] of the task family, by the name a message gives them.
RANGES = ("puck_speed", "gain", "restitution", "delay", "pos_noise", "vel_noise")

PRESETS: dict[str, dict[str, float]] = {
    # The authors' problem in their units: the paper's values and their training code's.
    "paper": dict(
        x_min=-20.0, x_max=20.0, y_max=10.0, goal_half_width=2.0,
        puck_radius=1.0, mallet_radius=2.0,
        dt=0.05, max_speed=10.0, max_accel=10.0,
        restitution=0.99, wall_restitution=0.99, impact_model=0,
        max_steps_in_episode=150, home_x=-17.0, home_y=0.0,
        spawn_x_lo=-11.4, spawn_x_hi=-1.0, spawn_y_lo=-5.0, spawn_y_hi=5.0,
        strike_bonus=50.0, accuracy_scale=100.0, accuracy_window=1.0, accuracy_decay=2.0,
        time_penalty=0.5, target_y=0.0, bank=0, backward_strike_zero=0,
        restitution_lo=0.99, restitution_hi=0.99, **_STATIONARY,
    ),
    # A real table (Air Hockey Challenge geometry) in metres and seconds. The limits and the reward
    # weights are ours, scaled so that each term keeps the weight it has in `paper`: the puck's
    # top speed is ~5 m/s, so V^2 <= ~25 against r_c = 10 and c = 10; the window w is where the
    # puck passes cleanly through the mouth, and d makes r_d fall by e^-2 over 0.1 m.
    "si": dict(
        x_min=-0.974, x_max=0.974, y_max=0.519, goal_half_width=0.125,
        puck_radius=0.03165, mallet_radius=0.04815,
        dt=0.05, max_speed=2.0, max_accel=10.0,
        restitution=0.8, wall_restitution=0.85, impact_model=0,
        max_steps_in_episode=150, home_x=-0.80, home_y=0.0,
        spawn_x_lo=-0.55, spawn_x_hi=-0.03165, spawn_y_lo=-0.26, spawn_y_hi=0.26,
        strike_bonus=10.0, accuracy_scale=10.0, accuracy_window=0.093, accuracy_decay=20.0,
        time_penalty=0.05, target_y=0.0, bank=0, backward_strike_zero=0,
        restitution_lo=0.8, restitution_hi=0.8, **_STATIONARY,
    ),
}

# The fixed evaluation layouts (puck centre), per preset: left, middle, right.
FIXED_LAYOUTS: dict[str, dict[str, tuple[float, float]]] = {
    "paper": {"left": (-5.0, -4.0), "middle": (-5.0, 0.0), "right": (-5.0, 4.0)},
    "si": {"left": (-0.2435, -0.2076), "middle": (-0.2435, 0.0), "right": (-0.2435, 0.2076)},
}

# Their names, in the order the metrics and the oracle files list them.
FIXED_NAMES = ("left", "middle", "right")

FIELD_NAMES = tuple(f.name for f in dataclasses.fields(EnvParams))


def _as_array(name: str, value: Any) -> jnp.ndarray:
    dtype = jnp.int32 if name in _INT_FIELDS else jnp.float32
    return jnp.asarray(value, dtype=dtype)


def validate(params):
    """Check a (possibly batched) parameter set on the host; raise ValueError naming the field.
    Takes an EnvParams, or any object with its fields as attributes."""
    v = {name: np.asarray(getattr(params, name)) for name in FIELD_NAMES}

    def need(cond, name, what):
        if not np.all(cond):
            raise ValueError(f"EnvParams.{name} = {v[name].tolist()!r}: {what}")

    for name in FIELD_NAMES:
        need(np.isfinite(v[name]), name, "must be finite")
    for name in ("dt", "max_speed", "max_accel", "puck_radius", "mallet_radius", "y_max",
                 "goal_half_width", "max_steps_in_episode"):
        need(v[name] > 0, name, "must be positive")
    for name in ("restitution", "wall_restitution"):
        need((v[name] >= 0) & (v[name] <= 1), name, "restitution must lie in [0, 1]")
    for name in ("accuracy_scale", "accuracy_window", "accuracy_decay", "time_penalty",
                 "strike_bonus"):
        need(v[name] >= 0, name, "must be non-negative")
    need(v["x_min"] < -2 * v["mallet_radius"], "x_min", "the agent's half must fit the mallet")
    need(v["x_max"] > v["puck_radius"], "x_max", "the opponent's goal line must lie at x > 0")
    need(v["goal_half_width"] <= v["y_max"], "goal_half_width", "the goal is wider than the table")
    need(np.isin(v["impact_model"], (0, 1)), "impact_model", "must be 0 (ideal) or 1 (authors')")
    need(np.isin(v["bank"], (-1, 0, 1, 2)), "bank",
         "must be 0 (direct), +1 or -1 (side wall), or 2 (direct, no side wall first)")
    need(np.isin(v["backward_strike_zero"], (0, 1)), "backward_strike_zero", "must be 0 or 1")
    need(np.abs(v["target_y"]) <= v["y_max"], "target_y", "the target lies off the goal line")
    # The mallet's home must be a legal, non-terminal position.
    need((v["home_x"] >= v["x_min"] + v["mallet_radius"]) & (v["home_x"] <= -v["mallet_radius"]),
         "home_x", "the mallet's home is off its half of the table")
    need(np.abs(v["home_y"]) <= v["y_max"] - v["mallet_radius"], "home_y",
         "the mallet's home is off the table")
    # The spawn box must lie in the agent's half, on the table, and clear of the mallet at home.
    need(v["spawn_x_lo"] <= v["spawn_x_hi"], "spawn_x_lo", "must not exceed spawn_x_hi")
    need(v["spawn_y_lo"] <= v["spawn_y_hi"], "spawn_y_lo", "must not exceed spawn_y_hi")
    need(v["spawn_x_lo"] >= v["x_min"] + v["puck_radius"], "spawn_x_lo", "spawn box off the table")
    need(v["spawn_x_hi"] <= -v["puck_radius"] + 1e-6, "spawn_x_hi",
         "spawn box must lie in the agent's half (x <= -puck_radius)")
    need(v["spawn_y_lo"] >= -v["y_max"] + v["puck_radius"], "spawn_y_lo", "spawn box off the table")
    need(v["spawn_y_hi"] <= v["y_max"] - v["puck_radius"], "spawn_y_hi", "spawn box off the table")
    gap_x = np.maximum(0.0, np.maximum(v["spawn_x_lo"] - v["home_x"],
                                       v["home_x"] - v["spawn_x_hi"]))
    gap_y = np.maximum(0.0, np.maximum(v["spawn_y_lo"] - v["home_y"],
                                       v["home_y"] - v["spawn_y_hi"]))
    need(np.hypot(gap_x, gap_y) > v["puck_radius"] + v["mallet_radius"], "spawn_x_lo",
         "the spawn box reaches the mallet at home: a puck could start in contact")
    # The task family's ranges.
    for name in RANGES:
        need(v[f"{name}_lo"] <= v[f"{name}_hi"], f"{name}_lo", f"must not exceed {name}_hi")
    for name in ("puck_speed_lo", "pos_noise_lo", "vel_noise_lo"):
        need(v[name] >= 0, name, "must be non-negative")
    need(v["gain_lo"] > 0, "gain_lo", "the motor gain must be positive")
    for name in ("restitution_lo", "restitution_hi"):
        need((v[name] >= 0) & (v[name] <= 1), name, "restitution must lie in [0, 1]")
    need(v["delay_lo"] >= 0, "delay_lo", "a command delay is a non-negative step count")
    need(v["delay_hi"] <= MAX_DELAY, "delay_hi", f"the longest command delay is {MAX_DELAY} steps")
    return params


def make_params(preset: str = "paper", **overrides: Any) -> EnvParams:
    """The preset's parameters with `overrides` applied and validated (ValueError if bad)."""
    if preset not in PRESETS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(PRESETS)}")
    unknown = sorted(set(overrides) - set(FIELD_NAMES))
    if unknown:
        raise ValueError(f"unknown EnvParams field(s) {unknown}; valid names: {list(FIELD_NAMES)}")
    values = {**PRESETS[preset], **overrides}
    # A restitution given alone sets the world's too (no range drawn): the model is the world.
    if "restitution" in overrides:
        for name in ("restitution_lo", "restitution_hi"):
            if name not in overrides:
                values[name] = overrides["restitution"]
    exact = {}
    for name, value in values.items():
        if isinstance(value, (bool, np.bool_)) or value is None or np.ndim(value) != 0:
            raise ValueError(f"EnvParams.{name} = {value!r}: not a number")
        try:
            exact[name] = float(value)
        except (TypeError, ValueError):
            raise ValueError(f"EnvParams.{name} = {value!r}: not a number") from None
        if name in _INT_FIELDS and np.isfinite(exact[name]) and (
            exact[name] != round(exact[name]) or abs(exact[name]) > 2**31 - 1
        ):
            raise ValueError(f"EnvParams.{name} = {value!r}: must be an integer step count")
    # Validate the values as given (float64), so messages show them unrounded; then cast.
    validate(types.SimpleNamespace(**exact))
    return EnvParams(**{name: _as_array(name, exact[name]) for name in FIELD_NAMES})


def fixed_layouts(preset: str = "paper") -> dict[str, tuple[float, float]]:
    """The paper's three test layouts (puck centre) for a preset: left, middle, right."""
    if preset not in FIXED_LAYOUTS:
        raise ValueError(f"unknown preset {preset!r}; choose one of {sorted(FIXED_LAYOUTS)}")
    return dict(FIXED_LAYOUTS[preset])
