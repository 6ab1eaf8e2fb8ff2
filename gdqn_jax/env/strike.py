"""The striking env of the paper (Sections 4 and 6): physics + rewards + observation.

Pure functions of one table; vmap them over keys, states, actions, layouts and params.

    obs = [m_x, m_vx, m_y, m_vy, p_x, p_vx, p_y, p_vy]   (the paper's state vector and order)

An episode ends (terminated) on a strike (good) or a mallet-wall contact (bad); reaching
`max_steps_in_episode` is a truncation, never a terminal state.
"""

from __future__ import annotations

from typing import Any

import chex
import jax
import jax.numpy as jnp

from gdqn_jax.env import actions, physics, rewards
from gdqn_jax.env.params import NUM_ACTIONS, OBS_SIZE, EnvParams
from gdqn_jax.env.state import (  # noqa: F401
    HISTORY_SIZE,
    EnvState,
    World,
    history,
    nominal_world,
    observation,
    sample_layout,
    sample_state,
    state_at,
)
from gdqn_jax.env.tasks import is_stationary, task_overrides, task_params


# Jitted so that every program of a process traces the step once and reuses its jaxpr (a trainer
# steps its tables, evaluates, and records episodes; XLA inlines the call).
def _command(state: EnvState, accel):
    """The command applied this step and the world after it: with a delay of k steps, the one
    chosen k steps ago (zero acceleration before the episode has chosen that many)."""
    w = state.world
    if w is None:
        return accel, None, None
    applied = jnp.where(w.delay == 0, accel, w.queue[jnp.maximum(w.delay - 1, 0)])
    queue = jnp.concatenate([accel[None], w.queue[:-1]])
    return applied, w.gain, w.replace(queue=queue, prev_vel=state.mallet_vel)


def _own_goal_time(pos, vel, horizon, params: EnvParams):
    """When, within [0, horizon], a free puck enters the agent's own goal (its centre reaches
    x_min + puck_radius cleanly inside the mouth); inf if it does not."""
    lo, hi = params.puck_box
    toward = vel[0] < -1e-12
    t = jnp.where(toward, (lo[0] - pos[0]) / jnp.where(toward, vel[0], -1.0), jnp.inf)
    y, _, _ = physics.fly_1d(pos[1], vel[1], jnp.where(t <= horizon, t, 0.0), lo[1], hi[1],
                             params.wall_restitution)
    inside = jnp.abs(y) <= params.goal_half_width - params.puck_radius
    return jnp.where(toward & (t <= horizon) & inside, t, jnp.inf)


# Jitted so that every program of a process traces the step once and reuses its jaxpr (a trainer
# steps its tables, evaluates, and records episodes; XLA inlines the call).
@jax.jit
def transition(state: EnvState, accel, params: EnvParams):
    """One step under a continuous acceleration [2] (clipped to the limits).

    Within the step the mallet moves linearly and the puck flies with its wall bounces; the strike
    is their earliest time of contact in [0, T] (`physics.first_contact`), so a fast mallet can
    neither pass through the puck nor graze it unseen, and a moving puck is met where it is.
    A wall contact earlier in the step than the impact pre-empts the strike. A contact that
    imparts no impulse (closing speed <= 0 at contact: an exact tangent graze) is not a strike:
    it pays nothing, ends nothing, and the mallet goes on through its step.

    The episode's world (`state.world`, docs/tasks.md) applies the command chosen `delay` steps
    ago, scaled by the motor gain, and strikes with its own restitution. A moving puck that gets
    out of the mallet's reach ends the episode unstruck: it crosses the centre line (its centre
    past x = puck_radius, where no mallet can touch it), or enters the agent's own goal. Both
    are terminal and pay only the time penalty, like a wall.
    Returns (state', reward, terminated, truncated, info).
    """
    dt = params.dt
    # Static: a state with a world is the task family's (a moving puck, a drawn world); one
    # without is today's task, whose puck rests until the strike, stepped by the program the
    # task always had (a fifth of the general one's cost: docs/performance.md).
    general = state.world is not None
    accel, gain, world = _command(state, accel)
    params_world = params.replace(restitution=world.restitution) if general else params
    m_pos, m_vel = state.mallet_pos, state.mallet_vel
    new_m_pos, new_m_vel = physics.integrate(m_pos, m_vel, accel, params, gain)

    lo, hi = params.mallet_box
    left_box, tau_wall = physics.wall_time(m_pos, m_vel, new_m_pos, lo, hi, dt)
    contact = params.puck_radius + params.mallet_radius
    # The puck: in flight until the impact (at rest in the stationary task), then the impulse,
    # then a free flight with wall bounces for the rest of the step. Without a strike it flies
    # (with bounces) for the whole step.
    if general:
        hit, tau_hit, puck_at, puck_vel_at = physics.first_contact(
            m_pos, m_vel, state.puck_pos, state.puck_vel, contact, dt, params
        )
    else:
        hit, tau_hit = physics.time_of_impact(
            state.puck_pos - m_pos, state.puck_vel - m_vel, contact, dt
        )
        puck_at, puck_vel_at = state.puck_pos + state.puck_vel * tau_hit, state.puck_vel
    mallet_at = m_pos + m_vel * tau_hit
    pushes = physics.closing_speed(m_vel, puck_vel_at, puck_at - mallet_at) > 0.0
    strike = hit & pushes & (tau_hit <= tau_wall)
    if general:
        own_goal_at = _own_goal_time(state.puck_pos, state.puck_vel, dt, params)
        strike = strike & (tau_hit <= own_goal_at)
    wall = left_box & ~strike
    v_after = physics.impact(m_vel, puck_vel_at, puck_at - mallet_at, params_world)
    puck_pos, puck_vel = physics.fly(
        jnp.where(strike, puck_at, state.puck_pos),
        jnp.where(strike, v_after, state.puck_vel),
        jnp.where(strike, dt - tau_hit, dt),
        params,
    )
    if general:
        own_goal = ~strike & ~wall & (own_goal_at <= dt)
        escaped = ~strike & ~wall & ~own_goal & (puck_pos[0] > params.puck_radius)
    else:  # a puck at rest never gets away unstruck
        own_goal = escaped = jnp.zeros((), jnp.bool_)

    cross = physics.goal_crossing(puck_at, v_after, params)
    reward = rewards.step_reward(strike, v_after, puck_at, cross, params)

    # The driven mallet is unaffected by the impact; a wall stops it on the boundary.
    clipped = jnp.clip(new_m_pos, lo, hi)
    new_m_vel = jnp.where(clipped != new_m_pos, 0.0, new_m_vel)

    time = state.time + 1
    terminated = strike | wall | own_goal | escaped
    truncated = (time >= params.max_steps_in_episode) & ~terminated
    new_state = EnvState(
        mallet_pos=clipped, mallet_vel=new_m_vel, puck_pos=puck_pos, puck_vel=puck_vel, time=time,
        world=world,
    )
    info = {
        "strike": strike,
        "wall": wall,
        "goal": strike & rewards.is_goal(cross, params),
        "cross_y": jnp.where(strike, cross.y, 0.0),
        # the rest of the crossing, for the goal-conditioned env (env/goals.py)
        "crosses": strike & cross.crosses,
        "first_wall": jnp.where(strike, cross.first_wall, 0.0),
        "cross_dist": jnp.where(strike, rewards.crossing_distance(cross, params), 2 * params.y_max),
        "puck_vel_after": jnp.where(strike, v_after, 0.0),
        # a moving puck's unstruck ends (never in the stationary task)
        "own_goal": own_goal,
        "escaped": escaped,
    }
    return new_state, reward, terminated, truncated, info


def check_stationary(params: EnvParams) -> None:
    """ValueError where concrete params draw (a moving puck, a world) but the env does not:
    its resets would silently leave the draws out. Traced params cannot be read: make the env
    with `draws=True` (or through `gdqn_jax.make`) for a task that draws."""
    if any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(params)):
        return
    if not is_stationary(params):
        raise ValueError("these EnvParams draw a moving puck or a world (env.tasks), but the "
                         "env was made without draws: use gdqn_jax.make(...) or "
                         "StrikeEnv(preset, draws=True)")


class StrikeEnv:
    """The striking env as a bundle of pure functions (gymnax style, explicit params).

    >>> env, params = gdqn_jax.make("AirHockeyStrike-v0")
    >>> obs, state = env.reset(jax.random.key(0), params)
    >>> obs, state, r, terminated, truncated, info = env.step(key, state, 12, params)
    """

    num_actions = NUM_ACTIONS

    def __init__(self, preset: str = "paper", task: str = "strike", draws: bool | None = None,
                 history: bool = False):
        task_overrides(task, preset)  # ValueError naming an unknown task or preset
        self.preset = preset
        self.task = task
        # Static: whether `reset` draws the task family's episodes (a moving puck, a world).
        # Off, a reset is today's stationary layout with no world, which the stationary step
        # program serves; `gdqn_jax.make` turns it on for any params that draw.
        self.draws = task != "strike" if draws is None else bool(draws)
        # Static: the observation ends with `state.history` (the last two commands chosen and
        # the mallet's previous velocity), from which a learner can tell the world's delay and
        # gain. Every state of a history env holds a world (the nominal one where nothing is
        # drawn), so its history is live on the stationary task too.
        self.history = bool(history)
        self.obs_size = OBS_SIZE + (HISTORY_SIZE if self.history else 0)

    def _with_world(self, state: EnvState, params: EnvParams) -> EnvState:
        if self.history and state.world is None:
            return state.replace(world=nominal_world(params))
        return state

    @property
    def default_params(self) -> EnvParams:
        """The params of this env's task on its preset (`env.tasks`)."""
        return task_params(self.task, self.preset)

    def reset(self, key, params: EnvParams):
        """A random episode: the puck in the spawn box, the mallet at home at rest; with `draws`,
        the puck at a drawn speed and heading and a world drawn from the params' ranges. All of
        it is a function of the key, and the layout is the same either way."""
        if self.draws:
            state = sample_state(key, params)
        else:
            check_stationary(params)
            state = self._with_world(state_at(params, sample_layout(key, params)), params)
        return self.observation(state), state

    def reset_at(self, params: EnvParams, puck_xy, puck_vel=None, world: World | None = None):
        """A given episode: the puck at puck_xy (at rest unless puck_vel is given), the mallet at
        home at rest, in the given world (default: the nominal one, what the params model)."""
        state = self._with_world(state_at(params, puck_xy, puck_vel, world), params)
        return self.observation(state), state

    def step(self, key, state: EnvState, action, params: EnvParams):
        """One step under grid action `action` (int in [0, 25)). The key is unused (the physics is
        deterministic) and kept for the gymnax signature. No auto-reset: see `step_autoreset`."""
        del key
        accel = actions.action_grid(params)[jnp.asarray(action, jnp.int32)]
        return self.step_accel(None, state, accel, params)

    def step_accel(self, key, state: EnvState, accel, params: EnvParams):
        """One step under a continuous acceleration [2], clipped per axis to max_accel (the path
        DDPG and the continuous planner use)."""
        del key
        accel = jnp.asarray(accel, jnp.float32)
        chex.assert_shape(accel, (2,))
        state = self._with_world(state, params)
        new_state, reward, terminated, truncated, info = transition(state, accel, params)
        return self.observation(new_state), new_state, reward, terminated, truncated, info

    def action_grid(self, params: EnvParams) -> jnp.ndarray:
        return actions.action_grid(params)

    def project(self, accel, params: EnvParams) -> jnp.ndarray:
        return actions.project(accel, params)

    def observation(self, state: EnvState) -> jnp.ndarray:
        """The paper's observation [8], and with `history` the state's history after it [14]."""
        if self.history:
            return jnp.concatenate([observation(state), history(state)])
        return observation(state)

    def __repr__(self) -> str:
        task = "" if self.task == "strike" else f", task={self.task!r}"
        draws = "" if self.draws == (self.task != "strike") else f", draws={self.draws}"
        hist = ", history=True" if self.history else ""
        return f"StrikeEnv(preset={self.preset!r}{task}{draws}{hist})"


def step_autoreset(env: StrikeEnv, key, state: EnvState, action, params: EnvParams,
                   accel: Any = None):
    """`env.step` followed, where the episode ended, by `env.reset(key)`.

    Returns (obs, state, reward, terminated, truncated, info) where obs and state are the new
    episode's after an end, and info["final_obs"] is always the true next observation of this
    transition, the one a replay buffer must store. Where the env draws, a state with no world
    steps in the nominal world, so that it merges with the reset's state.
    """
    if isinstance(state, EnvState) and getattr(env, "draws", False) and state.world is None:
        state = state.replace(world=nominal_world(params))
    if accel is None:
        obs, new_state, reward, terminated, truncated, info = env.step(key, state, action, params)
    else:
        obs, new_state, reward, terminated, truncated, info = env.step_accel(
            key, state, accel, params
        )
    reset_obs, reset_state = env.reset(key, params)
    done = terminated | truncated
    state_out = jax.tree.map(lambda r, s: jnp.where(done, r, s), reset_state, new_state)
    obs_out = jnp.where(done, reset_obs, obs)
    info = {**info, "final_obs": obs}
    return obs_out, state_out, reward, terminated, truncated, info
