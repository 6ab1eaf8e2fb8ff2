"""The Gymnasium face of the striking env (host side), its registration and its frames.

    import gymnasium, gdqn_jax
    env = gymnasium.make("gdqn_jax/AirHockeyStrike-v0", preset="paper", render_mode="rgb_array")
    obs, info = env.reset(seed=0, options={"puck_xy": (-5.0, 4.0)})
    obs, reward, terminated, truncated, info = env.step(12)

The env truncates itself at `max_steps_in_episode` (no TimeLimit wrapper is registered). The
vector env over the JAX batch is `gdqn_jax.wrappers.gym_vector.AirHockeyStrikeVectorGym`, also
reachable as `gymnasium.make_vec("gdqn_jax/AirHockeyStrike-v0", num_envs=N)`.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium
import jax
import numpy as np
from gymnasium import spaces

from gdqn_jax import make
from gdqn_jax.env.params import NUM_ACTIONS, OBS_SIZE, EnvParams
from gdqn_jax.env.tasks import TASK_IDS, TASKS
from gdqn_jax.wrappers.gymnax_view import observation_bounds
from gdqn_jax.wrappers.registration import ENV_ID, register_envs  # noqa: F401
from gdqn_jax.wrappers.render import (
    puck_path,
    render_frame,
    reset_at_jit,
    reset_jit,
    step_jit,
    teacher_jit,
)

RESET_OPTIONS = ("puck_xy", "puck_vel")


def check_task(task) -> str:
    """A task's name; ValueError naming an unknown one."""
    if task not in TASKS:
        raise ValueError(f"unknown task {task!r}; choose one of {sorted(TASKS)}")
    return task


def draw_key_seed(rng: np.random.Generator) -> np.uint32:
    """The JAX key seed of the next layout, drawn from the Gymnasium env's `np_random`."""
    return rng.integers(0, 2**32, dtype=np.uint32)


def observation_space(params: EnvParams) -> spaces.Box:
    """Box(8,) float32 holding every observation (see `gymnax_view.observation_bounds`)."""
    low, high = (np.asarray(b, np.float32) for b in observation_bounds(params))
    return spaces.Box(low=low, high=high, shape=(OBS_SIZE,), dtype=np.float32)


def check_action(action, num_actions: int = NUM_ACTIONS) -> int:
    """The grid action as a Python int; ValueError unless it is an integer in [0, num_actions)."""
    a = np.asarray(action)
    if a.shape != () or not np.issubdtype(a.dtype, np.integer):
        raise ValueError(
            f"action {action!r} is not in Discrete({num_actions}): expected an integer scalar in "
            f"[0, {num_actions}), got dtype {a.dtype} and shape {a.shape}"
        )
    if not 0 <= int(a) < num_actions:
        raise ValueError(
            f"action {int(a)} is not in Discrete({num_actions}): it must lie in [0, {num_actions})"
        )
    return int(a)


def check_puck_xy(puck_xy, params: EnvParams) -> np.ndarray:
    """A layout as float32 [2]; ValueError unless it is a finite point inside the spawn box."""
    try:
        xy = np.asarray(puck_xy, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"options['puck_xy'] = {puck_xy!r}: expected two numbers (x, y)") from None
    if xy.shape != (2,) or not np.all(np.isfinite(xy)):
        raise ValueError(
            f"options['puck_xy'] = {puck_xy!r}: expected two finite numbers (x, y), got shape "
            f"{xy.shape}"
        )
    lo = np.array([float(params.spawn_x_lo), float(params.spawn_y_lo)])
    hi = np.array([float(params.spawn_x_hi), float(params.spawn_y_hi)])
    tol = 1e-6 * max(1.0, float(params.y_max))
    if np.any(xy < lo - tol) or np.any(xy > hi + tol):
        raise ValueError(
            f"options['puck_xy'] = ({xy[0]:g}, {xy[1]:g}) lies outside the spawn box "
            f"x in [{lo[0]:g}, {hi[0]:g}], y in [{lo[1]:g}, {hi[1]:g}] (in the agent's half, "
            f"on the table, clear of the mallet at home)"
        )
    return xy.astype(np.float32)


def check_puck_vel(puck_vel) -> np.ndarray:
    """A puck's initial velocity as float32 [2]; ValueError unless two finite numbers."""
    try:
        v = np.asarray(puck_vel, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"options['puck_vel'] = {puck_vel!r}: expected two numbers") from None
    if v.shape != (2,) or not np.all(np.isfinite(v)):
        raise ValueError(f"options['puck_vel'] = {puck_vel!r}: expected two finite numbers "
                         f"(vx, vy), got shape {v.shape}")
    return v.astype(np.float32)


def check_can_step(state, done: bool) -> None:
    """ResetNeeded before the first reset, and after an episode's end."""
    if state is None:
        raise gymnasium.error.ResetNeeded("call reset() before step()")
    if done:
        raise gymnasium.error.ResetNeeded(
            "the episode has ended (terminated or truncated): call reset() before step()")


def check_options(options: Any, valid=RESET_OPTIONS) -> dict:
    """reset's options as a dict; ValueError for a non-mapping or a name not in `valid`."""
    if options is None:
        return {}
    if not isinstance(options, Mapping):
        raise ValueError(f"options must be a dict or None, got {type(options).__name__}")
    unknown = sorted(set(options) - set(valid))
    if unknown:
        raise ValueError(f"unknown reset option(s) {unknown}; valid options: {list(valid)}")
    return dict(options)


def step_info(info: dict) -> dict[str, Any]:
    """The host-side info of one step: Python bools and floats (and the puck's velocity)."""
    return {
        "strike": bool(info["strike"]),
        "wall": bool(info["wall"]),
        "goal": bool(info["goal"]),
        "cross_y": float(info["cross_y"]),
        "cross_dist": float(info["cross_dist"]),
        "puck_vel_after": np.asarray(info["puck_vel_after"], np.float32),
        "own_goal": bool(info["own_goal"]),
        "escaped": bool(info["escaped"]),
    }


class AirHockeyStrikeGym(gymnasium.Env):
    """The striking env of the paper as a `gymnasium.Env`: Discrete(25) grid accelerations and
    the paper's observation [m_x, m_vx, m_y, m_vy, p_x, p_vx, p_y, p_vy] (float32).

    Args:
        preset: "paper" (the authors' units) or "si" (metres, seconds).
        task: "strike" (the puck at rest, the world the model), "moving" or "randomized"
            (gdqn_jax.env.tasks; each has its own id, e.g. AirHockeyStrikeMoving-v0).
        render_mode: None or "rgb_array" (`render()` returns [H, W, 3] uint8 frames).
        render_width: the frames' width in pixels.
        **overrides: EnvParams fields, e.g. restitution=0.9; ValueError on a bad name or value.

    reset(seed, options): options may hold {"puck_xy": (x, y)}, a fixed layout in the spawn box,
    and with it {"puck_vel": (vx, vy)}, the puck's initial velocity (at rest by default); a
    fixed layout is played in the nominal world.
    info of a step: strike, wall, goal, own_goal, escaped (bool), cross_y, cross_dist (float),
    puck_vel_after.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, preset: str = "paper", render_mode: str | None = None,
                 render_width: int = 480, task: str = "strike", **overrides: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode = {render_mode!r}; available: {self.metadata['render_modes']} or None"
            )
        self.env, self.params = make(TASK_IDS[check_task(task)], preset=preset, **overrides)
        self.preset = preset
        self.task = task
        self.render_mode = render_mode
        self.render_width = int(render_width)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / float(self.params.dt))}
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self.observation_space = observation_space(self.params)
        self._state = None
        self._done = False
        self._trail: list[np.ndarray] = []
        self._strike: tuple[np.ndarray, np.ndarray] | None = None
        self._path: np.ndarray | None = None

    @property
    def state(self):
        """The pure env's EnvState (jax arrays), None before the first reset."""
        return self._state

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = check_options(options)
        # Always draw the key seed, so that a fixed layout does not shift the later random ones.
        key_seed = draw_key_seed(self.np_random)
        if "puck_vel" in options and "puck_xy" not in options:
            raise ValueError("options['puck_vel'] needs options['puck_xy'] (a fixed layout)")
        if "puck_xy" in options:
            vel = check_puck_vel(options.get("puck_vel", (0.0, 0.0)))
            obs, state = reset_at_jit(self.params, check_puck_xy(options["puck_xy"], self.params),
                                      vel)
        else:
            obs, state = reset_jit(key_seed, self.params, draws=self.env.draws)
        self._state = state
        self._done = False
        obs = np.asarray(obs, np.float32)
        self._trail = [obs[[0, 2]].astype(np.float64)]
        self._strike = None
        self._path = None
        return obs, {}

    def step(self, action):
        check_can_step(self._state, self._done)
        a = check_action(action)
        puck_before = np.asarray(self._state.puck_pos, np.float64)
        obs, state, reward, terminated, truncated, info = step_jit(self._state, a, self.params)
        obs, reward, terminated, truncated, info = jax.device_get(
            (obs, reward, terminated, truncated, info)
        )
        self._state = state
        terminated, truncated = bool(terminated), bool(truncated)
        self._done = terminated or truncated
        info = step_info(info)
        obs = np.asarray(obs, np.float32)
        self._trail.append(obs[[0, 2]].astype(np.float64))
        if info["strike"]:
            # Struck where it lay (a moving puck: within the step's travel of it).
            self._strike = (puck_before, info["puck_vel_after"].astype(np.float64))
        return obs, float(reward), terminated, truncated, info

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() called without a render_mode; make the env with render_mode='rgb_array'"
            )
            return None
        if self._state is None:
            raise gymnasium.error.ResetNeeded("call reset() before render()")
        if self._strike is not None and self._path is None:
            self._path = puck_path(self.params, *self._strike)
        return render_frame(self.params, self._state, trail=np.stack(self._trail),
                            path=self._path, size=self.render_width)

    def teacher_action(self) -> int:
        """The guidance policy's grid action in the current state (paper Section 4.5)."""
        if self._state is None:
            raise gymnasium.error.ResetNeeded("call reset() before teacher_action()")
        return int(teacher_jit(self._state, self.params))

    def __repr__(self) -> str:
        task = "" if self.task == "strike" else f", task={self.task!r}"
        return (f"AirHockeyStrikeGym(preset={self.preset!r}{task}, "
                f"render_mode={self.render_mode!r})")
