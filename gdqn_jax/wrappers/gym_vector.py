"""A Gymnasium vector env over the JAX batch: all tables step in one jit(vmap) call.

    envs = AirHockeyStrikeVectorGym(1024, preset="paper")
    obs, infos = envs.reset(seed=0)                 # env i is seeded with seed + i
    obs, rewards, terminated, truncated, infos = envs.step(actions)   # actions: int [num_envs]

Autoreset is Gymnasium's NEXT_STEP mode (the default of `SyncVectorEnv`): the step after an
episode ends resets that env (its action is ignored; reward 0, terminated = truncated = False and
its step infos masked out). With the same seed it returns what `SyncVectorEnv` over
`AirHockeyStrikeGym` returns, step for step: each env draws its layouts from its own `np_random`.
"""

from __future__ import annotations

from functools import partial
from typing import Any

import gymnasium
import jax
import jax.numpy as jnp
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from gdqn_jax import make
from gdqn_jax.env.params import NUM_ACTIONS
from gdqn_jax.env.state import nominal_world
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.env.tasks import TASK_IDS
from gdqn_jax.wrappers.gym import check_puck_xy, check_task, draw_key_seed, observation_space

RESET_OPTIONS = ("puck_xy",)

_ENV = StrikeEnv()
_DRAWING = StrikeEnv(draws=True)  # the task family's resets (a moving puck, a drawn world)


def _select(mask, a, b):
    return jax.tree.map(lambda x, y: jnp.where(mask.reshape(mask.shape + (1,) * (x.ndim - 1)),
                                               x, y), a, b)


def _reset_one(key_seed, puck_xy, use_xy, params, draws):
    env = _DRAWING if draws else _ENV
    _, random_state = env.reset(jax.random.key(key_seed), params)
    # with draws, a fixed layout in the nominal world, so that it merges with the drawn one
    _, fixed_state = env.reset_at(params, puck_xy, world=nominal_world(params) if draws else None)
    state = jax.tree.map(lambda f, r: jnp.where(use_xy, f, r), fixed_state, random_state)
    return _ENV.observation(state), state


@partial(jax.jit, static_argnames="draws")
def _vec_reset(states, mask, key_seeds, puck_xy, use_xy, params, draws=False):
    """Reset the envs where `mask`, keep the others."""
    obs, fresh = jax.vmap(_reset_one, in_axes=(0, 0, 0, None, None))(key_seeds, puck_xy, use_xy,
                                                                      params, draws)
    states = fresh if states is None else _select(mask, fresh, states)
    return jax.vmap(_ENV.observation)(states), states


@partial(jax.jit, static_argnames="draws")
def _vec_step(states, actions, autoreset, key_seeds, params, draws=False):
    """Step every env; the ones in `autoreset` (they ended last step) start a new episode."""
    obs, stepped, reward, terminated, truncated, info = jax.vmap(
        _ENV.step, in_axes=(None, 0, 0, None)
    )(None, states, actions, params)
    env = _DRAWING if draws else _ENV
    reset_obs, fresh = jax.vmap(lambda k: env.reset(jax.random.key(k), params))(key_seeds)
    states = _select(autoreset, fresh, stepped)
    obs = jnp.where(autoreset[:, None], reset_obs, obs)
    reward = jnp.where(autoreset, 0.0, reward)
    terminated = terminated & ~autoreset
    truncated = truncated & ~autoreset
    info = jax.tree.map(lambda x: jnp.where(
        autoreset.reshape(autoreset.shape + (1,) * (x.ndim - 1)), jnp.zeros_like(x), x), info)
    return obs, states, reward, terminated, truncated, info


class AirHockeyStrikeVectorGym(VectorEnv):
    """`num_envs` striking envs with one parameter set, stepped together under jit(vmap).

    Spaces: single Discrete(25) / Box(8,) float32; batched MultiDiscrete / Box(num_envs, 8).
    reset(seed, options): seed None, an int (env i gets seed + i) or a list of num_envs seeds;
    options may hold "puck_xy" ((2,) for all or (num_envs, 2)) and Gymnasium's "reset_mask".
    """

    metadata = {"autoreset_mode": AutoresetMode.NEXT_STEP, "render_modes": []}

    def __init__(self, num_envs: int, preset: str = "paper", render_mode: str | None = None,
                 task: str = "strike", **overrides: Any):
        if isinstance(num_envs, bool) or not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs = {num_envs!r}: must be a positive int")
        if render_mode is not None:
            raise ValueError(f"render_mode = {render_mode!r}: the vector env does not render; "
                             "draw frames with gdqn_jax.wrappers.render.render_frame")
        self.env, self.params = make(TASK_IDS[check_task(task)], preset=preset, **overrides)
        self.preset = preset
        self.task = task
        self.num_envs = int(num_envs)
        self.render_mode = None
        self.single_action_space = spaces.Discrete(NUM_ACTIONS)
        self.single_observation_space = observation_space(self.params)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self._rngs: list[np.random.Generator | None] = [None] * self.num_envs
        self._states = None
        self._autoreset = np.zeros(self.num_envs, dtype=bool)

    @property
    def states(self):
        """The batched EnvState (jax arrays, leading axis num_envs), None before reset."""
        return self._states

    def _seeds(self, seed) -> list[int | None]:
        if seed is None:
            return [None] * self.num_envs
        if isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            return [int(seed) + i for i in range(self.num_envs)]
        seeds = list(seed)
        if len(seeds) != self.num_envs:
            raise ValueError(f"seed: a list of seeds must have num_envs = {self.num_envs} "
                             f"entries, got {len(seeds)}")
        return seeds

    def reset(self, *, seed: int | list[int | None] | None = None,
              options: dict[str, Any] | None = None):
        if isinstance(seed, int | np.integer) and not isinstance(seed, bool):
            super().reset(seed=int(seed))
        options = dict(options or {})
        mask = options.pop("reset_mask", None)
        unknown = sorted(set(options) - set(RESET_OPTIONS))
        if unknown:
            raise ValueError(f"unknown reset option(s) {unknown}; valid options: "
                             f"{[*RESET_OPTIONS, 'reset_mask']}")
        if mask is None:
            mask = np.ones(self.num_envs, dtype=bool)
        else:
            mask = np.asarray(mask)
            if mask.shape != (self.num_envs,) or mask.dtype != np.bool_ or not mask.any():
                raise ValueError(f"options['reset_mask'] must be a bool array of shape "
                                 f"({self.num_envs},) with a True entry, got {mask!r}")
        if self._states is None and not mask.all():
            raise ValueError("options['reset_mask']: the first reset must reset every env")
        use_xy = np.zeros(self.num_envs, dtype=bool)
        puck_xy = np.zeros((self.num_envs, 2), np.float32)
        if "puck_xy" in options:
            try:
                xy = np.asarray(options["puck_xy"], dtype=np.float64)
            except (TypeError, ValueError):
                xy = np.asarray(None)
            if xy.shape == (2,):
                xy = np.broadcast_to(xy, (self.num_envs, 2))
            if xy.shape != (self.num_envs, 2):
                raise ValueError(f"options['puck_xy'] = {options['puck_xy']!r}: expected (x, y) "
                                 f"or an array of shape ({self.num_envs}, 2)")
            puck_xy = np.stack([check_puck_xy(row, self.params) for row in xy])
            use_xy = mask.copy()
        key_seeds = np.zeros(self.num_envs, np.uint32)
        for i, s in enumerate(self._seeds(seed)):
            if not mask[i]:
                continue
            if s is not None or self._rngs[i] is None:
                self._rngs[i], _ = seeding.np_random(s)
            key_seeds[i] = draw_key_seed(self._rngs[i])
        obs, self._states = _vec_reset(self._states, jnp.asarray(mask), key_seeds, puck_xy,
                                       use_xy, self.params, draws=self.env.draws)
        self._autoreset = np.where(mask, False, self._autoreset)
        return np.asarray(obs, np.float32), {}

    def step(self, actions):
        if self._states is None:
            raise gymnasium.error.ResetNeeded("call reset() before step()")
        a = np.asarray(actions)
        if a.shape != (self.num_envs,) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"actions must be integers of shape ({self.num_envs},) in "
                             f"Discrete({NUM_ACTIONS}), got dtype {a.dtype} and shape {a.shape}")
        if np.any((a < 0) | (a >= NUM_ACTIONS)):
            bad = a[(a < 0) | (a >= NUM_ACTIONS)]
            raise ValueError(f"actions {bad.tolist()} are not in Discrete({NUM_ACTIONS})")
        key_seeds = np.zeros(self.num_envs, np.uint32)
        for i in np.flatnonzero(self._autoreset):
            key_seeds[i] = draw_key_seed(self._rngs[i])
        autoreset = self._autoreset.copy()
        obs, self._states, reward, terminated, truncated, info = _vec_step(
            self._states, a.astype(np.int32), autoreset, key_seeds, self.params,
            draws=self.env.draws)
        obs, reward, terminated, truncated, info = jax.device_get(
            (obs, reward, terminated, truncated, info)
        )
        terminated = np.asarray(terminated, bool)
        truncated = np.asarray(truncated, bool)
        self._autoreset = terminated | truncated
        # Gymnasium's vector info: one array per key, and a mask "_key" of the envs that have it
        # (an env that was reset this step has no step info, as in SyncVectorEnv).
        stepped = ~autoreset
        infos: dict[str, Any] = {}
        for name in ("strike", "wall", "goal", "own_goal", "escaped"):
            infos[name] = np.asarray(info[name], bool)
            infos[f"_{name}"] = stepped.copy()
        for name in ("cross_y", "cross_dist"):
            infos[name] = np.asarray(info[name], np.float64)
            infos[f"_{name}"] = stepped.copy()
        infos["puck_vel_after"] = np.asarray(info["puck_vel_after"], np.float32)
        infos["_puck_vel_after"] = stepped.copy()
        if not stepped.any():
            infos = {}
        return (np.asarray(obs, np.float32), np.asarray(reward, np.float64), terminated,
                truncated, infos)

    def __repr__(self) -> str:
        return f"AirHockeyStrikeVectorGym(num_envs={self.num_envs}, preset={self.preset!r})"
