"""A gymnax-compatible view of the striking env, duck-typed (no gymnax dependency).

A JAX trainer written for gymnax environments (PureJaxRL, rejax) runs on it unchanged:

    env, params = gdqn_jax.make("AirHockeyStrike-v0")
    view = gdqn_jax.as_gymnax(env)
    obs, state = view.reset(key, view.default_params)
    obs, state, reward, done, info = view.step(key, state, action, view.default_params)

`step` auto-resets (the older gymnax convention): where `done = terminated | truncated`, obs and
state are the next episode's, and info["final_obs"] is the true next observation of this
transition. info["discount"] = 1 - terminated, so a time-limit cut bootstraps.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from gdqn_jax.env.goals import GOAL_OBS_SIZE, GoalParams, GoalStrikeEnv
from gdqn_jax.env.params import NUM_ACTIONS, OBS_SIZE, EnvParams
from gdqn_jax.env.strike import EnvState, StrikeEnv, step_autoreset
from gdqn_jax.env.tasks import TASK_IDS


def observation_bounds(params: EnvParams):
    """(low, high), each [8] float32, holding every observation the env can produce.

    Positions: the table. Velocities: the mallet's +-max_speed; the puck's +-(1 + e) sqrt(2)
    max_speed (1% margin), the fastest a puck at rest leaves a mallet at top speed on both axes
    (the walls only slow it down), e the largest of the model's and the world's. A moving puck
    adds (2 + e) times its top initial speed (the impulse law with relative velocity), and the
    observation noise 6 of its largest sd (a draw past that: about 2 in 10^9). Works on concrete
    and on traced params.
    """
    v_mallet = params.max_speed
    e = jnp.maximum(params.restitution, params.restitution_hi)
    v_puck = ((1.0 + e) * jnp.sqrt(2.0) * params.max_speed
              + (2.0 + e) * params.puck_speed_hi) * 1.01 + 6.0 * params.vel_noise_hi
    pos = 6.0 * params.pos_noise_hi
    high = jnp.stack([params.x_max, v_mallet, params.y_max, v_mallet,
                      params.x_max + pos, v_puck, params.y_max + pos, v_puck]).astype(jnp.float32)
    low = jnp.stack([params.x_min, -v_mallet, -params.y_max, -v_mallet,
                     params.x_min - pos, -v_puck, -params.y_max - pos, -v_puck]
                    ).astype(jnp.float32)
    return low, high


class Discrete:
    """gymnax-like discrete space {0, ..., n - 1}."""

    def __init__(self, num_categories: int):
        self.num_categories = int(num_categories)
        self.n = self.num_categories
        self.shape: tuple[int, ...] = ()
        self.dtype = jnp.int32

    def sample(self, key: jax.Array) -> jax.Array:
        return jax.random.randint(key, self.shape, 0, self.n).astype(self.dtype)

    def contains(self, x) -> jax.Array:
        x = jnp.asarray(x)
        integral = jnp.issubdtype(x.dtype, jnp.integer)
        return jnp.logical_and(integral, jnp.logical_and(x >= 0, x < self.n))

    def __repr__(self) -> str:
        return f"Discrete({self.n})"


class Box:
    """gymnax-like box [low, high] of a given shape and dtype."""

    def __init__(self, low, high, shape: tuple[int, ...], dtype=jnp.float32):
        self.low = low
        self.high = high
        self.shape = tuple(shape)
        self.dtype = dtype

    def sample(self, key: jax.Array) -> jax.Array:
        return jax.random.uniform(key, self.shape, minval=self.low, maxval=self.high).astype(
            self.dtype
        )

    def contains(self, x) -> jax.Array:
        x = jnp.asarray(x)
        if x.shape != self.shape:
            return jnp.asarray(False)
        return jnp.logical_and(jnp.all(x >= self.low), jnp.all(x <= self.high))

    def __repr__(self) -> str:
        return f"Box(shape={self.shape}, dtype={jnp.dtype(self.dtype).name})"


class GymnaxView:
    """The striking env behind gymnax's interface. `params=None` means `default_params`."""

    _kind = StrikeEnv

    def __init__(self, env: StrikeEnv):
        if not isinstance(env, self._kind):
            raise ValueError(f"{type(self).__name__} wraps a {self._kind.__name__}, got "
                             f"{type(env).__name__}")
        self._env = env
        self._default_params = env.default_params

    @property
    def default_params(self) -> EnvParams:
        """The task's EnvParams on the env's preset; `max_steps_in_episode` is the time limit, as
        in gymnax."""
        return self._default_params

    @property
    def name(self) -> str:
        return TASK_IDS[self._env.task]

    @property
    def num_actions(self) -> int:
        return NUM_ACTIONS

    @property
    def unwrapped(self) -> StrikeEnv:
        return self._env

    def _params(self, params: EnvParams | None) -> EnvParams:
        return self._default_params if params is None else params

    def reset(self, key: jax.Array, params: EnvParams | None = None):
        """(obs [8] float32, state): a random layout."""
        return self._env.reset(key, self._params(params))

    def step(self, key: jax.Array, state: EnvState, action, params: EnvParams | None = None):
        """(obs, state, reward, done, info), auto-resetting where done = terminated | truncated.

        info adds to the env's: "final_obs" (the true next obs), "terminated", "truncated" and
        "discount" = 1 - terminated (float32).
        """
        obs, state, reward, terminated, truncated, info = step_autoreset(
            self._env, key, state, action, self._params(params)
        )
        info = {
            **info,
            "terminated": terminated,
            "truncated": truncated,
            "discount": 1.0 - terminated.astype(jnp.float32),
        }
        return obs, state, reward, terminated | truncated, info

    def reset_env(self, key: jax.Array, params: EnvParams | None = None):
        """gymnax's reset without the wrapper logic (the same as `reset` here)."""
        return self.reset(key, params)

    def step_env(self, key: jax.Array, state: EnvState, action, params: EnvParams | None = None):
        """gymnax's non-resetting step: (obs, state, reward, done, info)."""
        obs, state, reward, terminated, truncated, info = self._env.step(
            key, state, action, self._params(params)
        )
        info = {**info, "terminated": terminated, "truncated": truncated,
                "discount": 1.0 - terminated.astype(jnp.float32)}
        return obs, state, reward, terminated | truncated, info

    def get_obs(self, state: EnvState, params: EnvParams | None = None) -> jax.Array:
        del params
        return self._env.observation(state)

    def action_space(self, params: EnvParams | None = None) -> Discrete:
        del params
        return Discrete(NUM_ACTIONS)

    def observation_space(self, params: EnvParams | None = None) -> Box:
        low, high = observation_bounds(self._params(params))
        return Box(low, high, (OBS_SIZE,), jnp.float32)

    def __repr__(self) -> str:
        return f"GymnaxView({self._env!r})"

    def __getattr__(self, name: str) -> Any:
        # Reach the pure env's extras (teacher_action, action_grid, reset_at) through the view.
        if name.startswith("_"):
            raise AttributeError(name)
        return getattr(self._env, name)


class GoalGymnaxView(GymnaxView):
    """The goal-conditioned env (env/goals.py) behind gymnax's interface: params are GoalParams,
    observations [10] (the paper's 8, then the goal [y_g, bank]); `reset_at(params, puck_xy,
    goal)` reaches the pure env's."""

    _kind = GoalStrikeEnv

    @property
    def name(self) -> str:
        return "AirHockeyGoal-v0"

    def observation_space(self, params: GoalParams | None = None) -> Box:
        p = self._params(params).env
        low, high = observation_bounds(p)
        wall = p.y_max - p.puck_radius
        low = jnp.concatenate([low, jnp.stack([-wall, -1.0]).astype(jnp.float32)])
        high = jnp.concatenate([high, jnp.stack([wall, 1.0]).astype(jnp.float32)])
        return Box(low, high, (GOAL_OBS_SIZE,), jnp.float32)
