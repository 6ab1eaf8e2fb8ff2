"""The Gymnasium face of the goal-conditioned striking env (env/goals.py), in the convention of
Gymnasium-Robotics' goal envs: a Dict observation and a vectorised `compute_reward`.

    env = gymnasium.make("gdqn_jax/AirHockeyGoal-v0", goals="uniform")
    obs, info = env.reset(seed=0, options={"puck_xy": (-5, 4), "goal": ("bank_plus", 0.5)})
    obs["observation"], obs["achieved_goal"], obs["desired_goal"]    # [8], [2], [2]
    obs, reward, terminated, truncated, info = env.step(12)
    env.unwrapped.compute_reward(obs["achieved_goal"], obs["desired_goal"], info) == reward

A goal is [y_g, bank] (bank 0 direct, +1 / -1 off the wall at y = +y_max / -y_max); the achieved
goal of a strike is [y*, first wall], where the puck crosses the goal line and which side wall
it touches first; before a strike (and after a wall contact or the time limit) it is [0, 0].

The paper's reward prices a strike by its speed towards the target too, not by the crossing
alone, so `compute_reward` reads the strike's impulse from `info` (strike, crosses,
puck_vel_after, strike_pos). Stable-Baselines3's `HerReplayBuffer` passes the stored infos when
made with `copy_info_dict=True`; without them `compute_reward` says so. The step's reward is
`compute_reward`'s, which equals the pure env's to float32 rounding.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces

from gdqn_jax.env.goals import (
    GOAL_SIZE,
    GoalStrikeEnv,
    check_goal,
    goal_params,
    goal_reward,
    parse_goals,
    validate_goals,
    with_goal,
)
from gdqn_jax.env.params import NUM_ACTIONS, make_params
from gdqn_jax.teachers.skill import goal_teacher_action
from gdqn_jax.wrappers.gym import (
    check_action,
    check_can_step,
    check_options,
    check_puck_xy,
    draw_key_seed,
    observation_space,
)
from gdqn_jax.wrappers.registration import GOAL_ENV_ID, register_goal_env  # noqa: F401
from gdqn_jax.wrappers.render import puck_path, render_frame

GOAL_RESET_OPTIONS = ("puck_xy", "goal")
REWARD_INFO = {"strike": 1, "crosses": 1, "puck_vel_after": 2, "strike_pos": 2}  # key: width
_BATCH = 256  # compute_reward pads to whole blocks of this: one program, the same bits anywhere

_ENV = GoalStrikeEnv()
_step = jax.jit(lambda state, action, params: _ENV.step(None, state, action, params))
_reset = jax.jit(lambda key_seed, params: _ENV.reset(jax.random.key(key_seed), params))
_reset_at = jax.jit(_ENV.reset_at)
_teacher = jax.jit(goal_teacher_action)
_rewards = jax.jit(jax.vmap(goal_reward, in_axes=(0, 0, 0, 0, 0, 0, None, None)))


def goal_space(params) -> spaces.Box:
    """Box(2,) of goals [y, bank]: y wherever a crossing can be (the puck box), bank in [-1, 1]."""
    wall = float(params.y_max) - float(params.puck_radius)
    return spaces.Box(low=np.float32([-wall, -1.0]), high=np.float32([wall, 1.0]),
                      shape=(GOAL_SIZE,), dtype=np.float32)


def _info_arrays(info, n: int) -> list[np.ndarray]:
    """REWARD_INFO's arrays, each [n, width], for n transitions: from one info dict (one
    transition priced under n goals, or batched arrays) or a sequence of n info dicts (what
    SB3's HerReplayBuffer passes)."""
    rows = None
    if not isinstance(info, Mapping):
        rows = [] if info is None else list(np.asarray(info, dtype=object).reshape(-1))
        if len(rows) != n or not all(isinstance(r, Mapping) for r in rows):
            raise ValueError(f"compute_reward: info must be a step's info dict or one per "
                             f"transition ({n}), got {type(info).__name__} of {len(rows)}")
    out = []
    for key, width in REWARD_INFO.items():
        try:
            a = np.asarray(info[key]) if rows is None else np.stack(
                [np.asarray(r[key]) for r in rows])
        except KeyError:
            raise ValueError(_missing(key)) from None
        if a.size not in (width, n * width):
            raise ValueError(f"compute_reward: info[{key!r}] has shape {a.shape}, not one value "
                             f"per transition ({n})")
        out.append(np.broadcast_to(a.reshape(-1, width), (n, width)))
    return out


def _missing(key: str) -> str:
    return (f"compute_reward needs the step's info {list(REWARD_INFO)} (the strike's impulse "
            f"prices it under another goal); {key!r} is missing. With SB3's HerReplayBuffer "
            f"pass replay_buffer_kwargs=dict(copy_info_dict=True)")


class AirHockeyGoalGym(gymnasium.Env):
    """The goal-conditioned striking env as a `gymnasium.Env` (Gymnasium-Robotics' goal-env
    convention): Discrete(25) actions; Dict observations with "observation" (the paper's 8
    numbers), "achieved_goal" and "desired_goal" (each [y, bank]).

    Args:
        preset: "paper" or "si".
        goals: the episodes' goal distribution, spelt as `goals.parse_goals` reads it
            ("fixed", "fixed:bank_plus:0.5", "uniform", "uniform:direct,bank_plus",
            "skill:bank_minus"), or a `GoalDistribution`.
        render_mode: None or "rgb_array".
        goal_reward: what a goal's accuracy term pays for (`goals.GOAL_REWARDS`): "skill" (only
            the goal's path: no side wall first for direct, its own wall first for a bank) or
            "any" (the paper's: a direct goal's whatever the path).
        **overrides: EnvParams fields.

    reset(seed, options): options may hold "puck_xy" (a layout in the spawn box) and "goal"
    ([y_g, bank] or (skill name, y_g)). info of a step: the striking env's, with achieved_goal,
    desired_goal, is_success (a goal with the goal's skill), crosses and strike_pos.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 20}

    def __init__(self, preset: str = "paper", goals: Any = "uniform",
                 render_mode: str | None = None, render_width: int = 480,
                 goal_reward: str = "skill", **overrides: Any):
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode = {render_mode!r}; available: {self.metadata['render_modes']} or None"
            )
        env_params = make_params(preset, **overrides)
        dist = parse_goals(goals, env_params) if isinstance(goals, str) else validate_goals(
            goals, env_params)
        self.params = goal_params(env_params, dist, goal_reward)
        self.preset = preset
        self.render_mode = render_mode
        self.render_width = int(render_width)
        self.metadata = {**self.metadata, "render_fps": round(1.0 / float(env_params.dt))}
        self.action_space = spaces.Discrete(NUM_ACTIONS)
        self.observation_space = spaces.Dict({
            "observation": observation_space(env_params),
            "achieved_goal": goal_space(env_params),
            "desired_goal": goal_space(env_params),
        })
        self._state = None
        self._done = False
        self._trail: list[np.ndarray] = []
        self._path: np.ndarray | None = None

    @property
    def state(self):
        """The pure env's GoalState, None before the first reset."""
        return self._state

    def _obs(self, flat, achieved) -> dict[str, np.ndarray]:
        flat = np.asarray(flat, np.float32)
        return {"observation": flat[:8].copy(), "achieved_goal": np.asarray(achieved, np.float32),
                "desired_goal": flat[8:].copy()}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        options = check_options(options, GOAL_RESET_OPTIONS)
        key_seed = draw_key_seed(self.np_random)  # always drawn: fixed options shift nothing
        env_params = self.params.env
        xy = check_puck_xy(options["puck_xy"], env_params) if "puck_xy" in options else None
        goal = check_goal(options["goal"], env_params) if "goal" in options else None
        obs, state = _reset(key_seed, self.params)
        if xy is not None or goal is not None:
            xy = np.asarray(state.env.puck_pos) if xy is None else xy
            goal = np.asarray(state.goal) if goal is None else goal
            obs, state = _reset_at(self.params, xy, goal)
        self._state, self._done = state, False
        self._trail = [np.asarray(state.env.mallet_pos, np.float64)]
        self._path = None
        obs = self._obs(jax.device_get(obs), np.zeros(GOAL_SIZE))
        return obs, {}

    def step(self, action):
        check_can_step(self._state, self._done)
        a = check_action(action)
        obs, state, _, terminated, truncated, info = jax.device_get(
            _step(self._state, a, self.params))
        self._state = state
        terminated, truncated = bool(terminated), bool(truncated)
        self._done = terminated or truncated
        info = {
            "strike": bool(info["strike"]), "wall": bool(info["wall"]), "goal": bool(info["goal"]),
            "is_success": bool(info["is_success"]), "crosses": bool(info["crosses"]),
            "cross_y": float(info["cross_y"]), "first_wall": float(info["first_wall"]),
            "puck_vel_after": np.asarray(info["puck_vel_after"], np.float32),
            "strike_pos": np.asarray(info["strike_pos"], np.float32),
        }
        obs = self._obs(obs, [info["cross_y"], info["first_wall"]])
        reward = float(self.compute_reward(obs["achieved_goal"], obs["desired_goal"], info))
        self._trail.append(np.asarray(state.env.mallet_pos, np.float64))
        if info["strike"]:
            self._path = puck_path(self.params.env, info["strike_pos"], info["puck_vel_after"])
        return obs, reward, terminated, truncated, info

    def compute_reward(self, achieved_goal, desired_goal, info):
        """The reward of transitions whose achieved goal was `achieved_goal`, had their goal been
        `desired_goal` (each [..., 2]); `info`: their step infos (one dict, or one per
        transition). Returns a float32 array of the batch's shape (a 0-d one for one goal)."""
        achieved = np.asarray(achieved_goal, np.float32)
        desired = np.asarray(desired_goal, np.float32)
        if achieved.shape != desired.shape or achieved.shape[-1:] != (GOAL_SIZE,):
            raise ValueError(f"compute_reward: achieved_goal {achieved.shape} and desired_goal "
                             f"{desired.shape} must both be [..., {GOAL_SIZE}]")
        batch = achieved.shape[:-1]
        n = int(np.prod(batch, dtype=np.int64))
        strike, crosses, vel, pos = _info_arrays(info, n)
        cols = [achieved.reshape(n, 2), desired.reshape(n, 2), strike[:, 0].astype(bool),
                crosses[:, 0].astype(bool), vel.astype(np.float32), pos.astype(np.float32)]
        out = np.empty(n, np.float32)
        for start in range(0, n, _BATCH):
            part = [c[start:start + _BATCH] for c in cols]
            m = len(part[0])
            padded = [np.concatenate([c, np.repeat(c[-1:], _BATCH - m, axis=0)]) for c in part]
            out[start:start + m] = np.asarray(_rewards(*padded, self.params.env,
                                                          self.params.reward))[:m]
        return out.reshape(batch)

    def render(self):
        if self.render_mode is None:
            gymnasium.logger.warn(
                "render() called without a render_mode; make the env with render_mode='rgb_array'")
            return None
        if self._state is None:
            raise gymnasium.error.ResetNeeded("call reset() before render()")
        params = jax.device_get(with_goal(self.params.env, self._state.goal,
                                          self.params.reward))
        return render_frame(params, self._state.env, trail=np.stack(self._trail),
                            path=self._path, size=self.render_width)

    def teacher_action(self, goal_bonus: float = 100.0) -> int:
        """The aimed teacher's grid action towards the episode's goal (`GoalStrikeEnv`)."""
        if self._state is None:
            raise gymnasium.error.ResetNeeded("call reset() before teacher_action()")
        return int(_teacher(self._state, self.params, jnp.float32(goal_bonus)))

    def __repr__(self) -> str:
        return f"AirHockeyGoalGym(preset={self.preset!r})"
