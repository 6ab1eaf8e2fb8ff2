"""One episode from a layout as a pure function, and the same episode recorded on the host.

`rollout` plays a closed-loop policy, `rollout_plan` an open-loop plan. Both are one `lax.scan`
over a fixed horizon with a done mask: the episode's first end (a strike, a wall or the time
limit) fixes its outcome, and the steps after it count for nothing. Fixed shapes keep them
jittable and vmappable over layouts, params and policies; the evaluation, the evaluation set's
states, the oracle's search and the teacher's plans are all this scan. (A while_loop that stopped
at the end would be no faster under vmap: it runs until the batch's last episode ends, and an
episode whose mallet stops short of the puck runs to the cap.)

    teacher = lambda obs: teacher_action(state_from_obs(obs), params)  # gdqn_jax.teachers
    out = jax.jit(jax.vmap(lambda xy: rollout(env, params, xy, teacher)))(layouts)  # out.ret [L]
    ep = record_episode(params, (-5.0, -4.0), teacher)   # host: states, actions, rewards

With `record=True` the result also holds the `Trajectory` of every step of the horizon, `live`
marking the episode's. `record_episode` and `record_plan` run that jitted, with the params as
arguments (so the program does not fold them in as constants), and cut it to the episode: the
`Episode` that the renderer draws, `policy.play` reports and `oracle.replay` checks.
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax.env.params import NUM_ACTIONS, EnvParams
from gdqn_jax.env.state import EnvState, state_from_obs
from gdqn_jax.env.strike import StrikeEnv

NO_OP = NUM_ACTIONS // 2  # grid action (0, 0): the centre of the symmetric 5x5 grid


class Trajectory(NamedTuple):
    """Every step of a recorded rollout, over its whole horizon T."""

    states: EnvState  # [T + 1]: states[0] is the layout, states[t + 1] follows action[t]
    action: jax.Array  # [T] grid actions, or [T, 2] accelerations as the policy gave them
    reward: jax.Array  # [T] float32
    terminated: jax.Array  # [T] bool
    truncated: jax.Array  # [T] bool
    live: jax.Array  # [T] bool: the step belongs to the episode (before its end and the limit)
    info: dict  # [T] the env's info of each step


class Rollout(NamedTuple):
    """The outcome of one episode from one layout (with `record`, its trajectory too)."""

    ret: jax.Array  # float32: the rewards summed in step order until the episode ends
    goal: jax.Array  # bool: the episode ended with a goal
    strike: jax.Array  # bool: the episode ended with a strike
    steps: jax.Array  # int32: its length (the step of the strike or the wall, or the horizon)
    trajectory: Trajectory | None = None


def _unroll(env: StrikeEnv, params: EnvParams, puck_xy, act, xs, length, continuous: bool,
            record: bool, limit, puck_vel=None, world=None, on_state: bool = False) -> Rollout:
    """The one loop: `act(obs, x)` per step, x the scan's input (None, or a plan's action);
    with `on_state`, `act(state, x)` on the true env state (a privileged teacher's)."""
    obs0, state = env.reset_at(params, puck_xy, puck_vel, world)
    env_step = env.step_accel if continuous else env.step

    def body(carry, x):
        s, obs, done, ret, goal, strike, steps = carry
        a = act(s if on_state else obs, x)
        obs2, s2, r, term, trunc, info = env_step(None, s, a, params)
        live = ~done if limit is None else ~done & (steps < limit)
        ret = ret + jnp.where(live, r, 0.0)
        goal = goal | (live & info["goal"])
        strike = strike | (live & info["strike"])
        steps = steps + live.astype(jnp.int32)
        out = Trajectory(s2, a, r, term, trunc, live, info) if record else None
        return (s2, obs2, done | term | trunc, ret, goal, strike, steps), out

    init = (state, obs0, jnp.bool_(False), jnp.float32(0), jnp.bool_(False),
            jnp.bool_(False), jnp.int32(0))
    (_, _, _, ret, goal, strike, steps), out = jax.lax.scan(body, init, xs, length=length)
    if record:
        states = jax.tree.map(lambda first, rest: jnp.concatenate([first[None], rest]), state,
                              out.states)
        out = out._replace(states=states)
    return Rollout(ret=ret, goal=goal, strike=strike, steps=steps, trajectory=out)


def rollout(env: StrikeEnv, params: EnvParams, puck_xy, policy: Callable, max_steps=None,
            continuous: bool = False, *, record: bool = False, limit=None, puck_vel=None,
            world=None, on_state: bool = False) -> Rollout:
    """One episode of `policy(obs)` from the layout puck_xy, over `max_steps` steps (static;
    default: the params' episode cap, read on the host, so pass it when the params are traced).

    The policy returns a grid action, or with `continuous` an acceleration [2] (the env clips
    it to the limits). `limit` (traced, optional) ends the episode after that many steps.
    With `record` the result holds the `Trajectory`. `puck_vel` and `world`: the episode's
    initial puck velocity and its world (`env.state.World`; default: at rest, nominal).
    `on_state` (static): the policy is one of the true env state, world included, not of the
    observation (a teacher for training, such as `teachers.privileged`)."""
    horizon = int(params.max_steps_in_episode) if max_steps is None else int(max_steps)
    return _unroll(env, params, puck_xy, lambda obs, _: policy(obs), None, horizon, continuous,
                   record, limit, puck_vel, world, on_state)


def rollout_plan(env: StrikeEnv, params: EnvParams, puck_xy, plan, continuous: bool = False,
                 *, record: bool = False, limit=None, puck_vel=None, world=None) -> Rollout:
    """One episode of an open-loop plan ([H] grid actions, or [H, 2] accelerations) from the
    layout puck_xy: the horizon is the plan's length, and a plan longer than its episode scores
    the episode only. `puck_vel`, `world`: as in `rollout`."""
    return _unroll(env, params, puck_xy, lambda obs, a: a, plan, None, continuous, record, limit,
                   puck_vel, world)


def live_actions(out: Rollout, fill) -> jax.Array:
    """A recorded rollout's actions as an open-loop plan of its horizon: `fill` after its end.
    The env is deterministic, so `rollout_plan` of it replays the episode."""
    traj = out.trajectory
    live = traj.live.reshape(traj.live.shape + (1,) * (traj.action.ndim - 1))
    return jnp.where(live, traj.action, fill)


# ------------------------------------------------------------------------------------ host side


@dataclasses.dataclass
class Episode:
    """One episode on the host, cut to its steps: states[0] is the layout, states[t + 1]
    follows actions[t]."""

    states: list  # EnvState per step, host numpy
    actions: np.ndarray  # [steps] int32 grid actions, or [steps, 2] float32 accelerations
    rewards: np.ndarray  # [steps] float32
    infos: list  # the env's info dict per step, host numpy
    terminated: bool = False
    truncated: bool = False
    ret: float = 0.0  # the float32 sum of the rewards in step order, as the rollout adds them

    @property
    def steps(self) -> int:
        return len(self.actions)

    @property
    def episode_return(self) -> float:
        """The rewards' sum in float64."""
        return float(np.sum(np.asarray(self.rewards, np.float64)))

    @property
    def strike(self) -> bool:
        return bool(self.infos and self.infos[-1]["strike"])

    @property
    def goal(self) -> bool:
        return bool(self.infos and self.infos[-1]["goal"])

    @property
    def wall(self) -> bool:
        return bool(self.infos and self.infos[-1]["wall"])

    @property
    def strike_pos(self) -> np.ndarray | None:
        """The puck's centre at the impact: it rests until then, so where it lay."""
        return np.asarray(self.states[-2].puck_pos, np.float64) if self.strike else None

    @property
    def strike_vel(self) -> np.ndarray | None:
        """The puck's velocity just after the impact."""
        return np.asarray(self.infos[-1]["puck_vel_after"], np.float64) if self.strike else None

    @property
    def cross_y(self) -> float | None:
        return float(self.infos[-1]["cross_y"]) if self.strike else None

    @property
    def mallet_trail(self) -> np.ndarray:
        return np.stack([np.asarray(s.mallet_pos, np.float64) for s in self.states])


def episode_of(out: Rollout) -> Episode:
    """The host `Episode` of a recorded rollout (one layout), cut to its steps."""
    out = jax.device_get(out)
    traj, n = out.trajectory, int(out.steps)
    at = lambda tree, i: jax.tree.map(lambda x: np.asarray(x[i]), tree)  # noqa: E731
    return Episode(
        states=[at(traj.states, i) for i in range(n + 1)],
        actions=np.asarray(traj.action[:n]),
        rewards=np.asarray(traj.reward[:n], np.float32),
        infos=[at(traj.info, i) for i in range(n)],
        terminated=bool(n and traj.terminated[n - 1]),
        truncated=bool(n and traj.truncated[n - 1]),
        ret=float(out.ret),
    )


# The recorded rollouts are the pure env's: the params carry everything that differs between
# envs, so one instance serves every preset and one compile serves each policy.
_ENV = StrikeEnv()
_HISTORY_ENV = StrikeEnv(history=True)  # for a policy that reads the observation's history


@dataclasses.dataclass(frozen=True)
class OnState:
    """A policy of the state (EnvState -> action) as one of the observation. The state is
    rebuilt from the observation (time 0); equal for the same function, so a jitted rollout of
    it compiles once."""

    fn: Callable[[EnvState], Any]

    def __call__(self, obs):
        return self.fn(state_from_obs(obs))


@functools.partial(jax.jit, static_argnames=("policy", "horizon", "continuous", "history"))
def _recorded(params, puck_xy, limit, args, *, policy, horizon, continuous, history=False):
    env = _HISTORY_ENV if history else _ENV
    return rollout(env, params, puck_xy, lambda obs: policy(*args, obs), horizon, continuous,
                   record=True, limit=limit)


@functools.partial(jax.jit, static_argnames=("continuous",))
def _recorded_plan(params, puck_xy, plan, limit, *, continuous):
    return rollout_plan(_ENV, params, puck_xy, plan, continuous, record=True, limit=limit)


def record_episode(params: EnvParams, puck_xy, policy: Callable, *, args: tuple = (),
                   max_steps: int | None = None, continuous: bool = False,
                   history: bool = False) -> Episode:
    """`policy(*args, obs)`'s episode from a layout, recorded: the rollout jitted (one compile
    per policy function; `args`, e.g. network parameters, and the params are its arguments),
    ended by the episode's end or after `max_steps` steps. `history`: the policy reads the
    observation's history (`StrikeEnv(history=True)`)."""
    horizon = int(params.max_steps_in_episode)
    limit = horizon if max_steps is None else min(int(max_steps), horizon)
    out = _recorded(params, jnp.asarray(puck_xy, jnp.float32), jnp.int32(limit), tuple(args),
                    policy=policy, horizon=horizon, continuous=continuous,
                    history=bool(history))
    return episode_of(out)


def record_plan(params: EnvParams, puck_xy, actions) -> Episode:
    """Open-loop `actions` ([n] grid indices, or [n, 2] accelerations) from a layout, recorded
    until the episode ends or the actions run out. The plan is padded to the episode cap, so
    one program serves every length."""
    actions = np.asarray(actions)
    continuous = actions.ndim == 2
    if continuous and actions.shape[-1] != 2:
        raise ValueError(f"accelerations must be [n, 2], got shape {actions.shape}")
    if actions.ndim not in (1, 2):
        raise ValueError(f"actions must be [n] grid indices or [n, 2] accelerations, got shape "
                         f"{actions.shape}")
    horizon = int(params.max_steps_in_episode)
    dtype, fill = (np.float32, 0.0) if continuous else (np.int32, NO_OP)
    plan = np.full((horizon,) + actions.shape[1:], fill, dtype)
    n = min(len(actions), horizon)
    plan[:n] = actions[:n]
    out = _recorded_plan(params, jnp.asarray(puck_xy, jnp.float32), jnp.asarray(plan),
                         jnp.int32(n), continuous=continuous)
    return episode_of(out)
