"""Inputs of the Q-network: the raw observation, or it with features a striker's geometry gives.

The observation [m_x, m_vx, m_y, m_vy, p_x, p_vx, p_y, p_vy] holds everything, but the skill is a
function of relative quantities: where the mallet is against the puck and against the line from
the puck to the target. A network fed absolute positions must rebuild those products and
rotations itself for every layout. The feature sets, each a pure function of one observation
(any leading axes are vmapped), are:

- ``raw``: the observation scaled by the table's half-length and twice the top speed (the paper's
  input, and the trainer's default);
- ``geom``: raw, plus the puck relative to the mallet, the unit vector from the puck to the target
  point on the goal line, the puck-from-mallet offset and the mallet's velocity in that vector's
  frame, their distance, and the mallet's clearance to the four walls of its box. Geometry
  only: nothing here knows how to strike;
- ``line``: geom, plus the strike straight at the target in closed form: the contact normal
  along the puck-to-target line, the contact point c = p - (r_puck + r_mallet) n and the
  run-up start behind it (the run-up distance of the discrete dynamics, clipped to the mallet's
  box), both relative to the mallet. Geometry and kinematics only: no search, no impact model,
  no teacher; the aim features' layout, with the straight line's normal for the searched one.
- ``learned_aim``: the aim features' layout for the aim of a learned network
  (`gdqn_jax.agents.learned_aim`: fitted to the teacher's aims before training, then frozen),
  which the Q-network computes from the puck and hands in (`aim`, required). At run time:
  the observation and a small network, no search, no impact model, no teacher.
- ``aim``: geom, plus the aimed teacher's chosen contact normal for this puck
  (`gdqn_jax.teachers.aimed.aim`: a function of the puck and the params alone) and the contact point
  and run-up start it implies, relative to the mallet. This hands the network the aim of a
  hand-made planner; the control (approach, run-up, timing) is still its to learn.
- ``advice``: aim, plus the aimed teacher's grid action in this state, one-hot over the 25
  actions. The teacher's suggestion becomes an input the Q-network can follow, or leave where
  its values say another action is worth more: the controller's action as an input (action
  advice), not residual learning, which adds a learned correction to the controller's output.
  The policy it learns needs the teacher at run time, as the aim features already do.
- ``intercept``: geom, plus the intercepting teacher's strike for a moving puck
  (`gdqn_jax.teachers.intercept.intercept`, planned from the observation with the nominal
  model): the contact normal at the predicted contact, the contact point and run-up start
  relative to the mallet, and the time to the strike. Like ``aim``, it needs the planner at run
  time; it measures what handing the learner the aim at a moving puck is worth.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp

from gdqn_jax.env import rewards
from gdqn_jax.env.params import GRID_LEVELS, NUM_ACTIONS, OBS_SIZE, EnvParams, make_params
from gdqn_jax.env.state import state_from_obs
from gdqn_jax.teachers import aimed, intercept

FEATURES = ("raw", "geom", "line", "learned_aim", "aim", "advice", "intercept")
AIMED = ("learned_aim", "aim", "advice")  # the sets that take an aim


def obs_scale(params: EnvParams) -> jax.Array:
    """Input scaling of the Q-network: positions by the half-length of the table, velocities by
    twice the mallet's top speed (a struck puck moves up to ~2.8 times faster)."""
    pos, vel = params.x_max, 2.0 * params.max_speed
    return jnp.stack([pos, vel, pos, vel, pos, vel, pos, vel]).astype(jnp.float32)


def history_scale(params: EnvParams) -> jax.Array:
    """Input scaling of the history (`env.state.history`): commands by max_accel, the previous
    velocity as the observation's velocities."""
    acc, vel = params.max_accel, 2.0 * params.max_speed
    return jnp.stack([acc, acc, acc, acc, vel, vel]).astype(jnp.float32)


def _to_target(puck_pos, params: EnvParams) -> jax.Array:
    """The vector from the puck to the target point on the opponent's goal line (for a bank
    shot its mirror image across the chosen wall, `rewards.target_point`: the unfolded path)."""
    return rewards.target_point(params) - puck_pos


def _geom(obs, params: EnvParams) -> jax.Array:
    pos, vel = params.x_max, params.max_speed
    m, mv, p = obs[jnp.array([0, 2])], obs[jnp.array([1, 3])], obs[jnp.array([4, 6])]
    d = p - m
    to_target = _to_target(p, params)
    u = to_target / jnp.linalg.norm(to_target)
    rot = lambda v: jnp.stack([u[0] * v[0] + u[1] * v[1], -u[1] * v[0] + u[0] * v[1]])
    lo, hi = params.mallet_box
    return jnp.concatenate([
        d / pos, u, rot(d) / pos, rot(mv) / vel, jnp.linalg.norm(d, keepdims=True) / pos,
        (m - lo) / pos, (hi - m) / pos,
    ])


def _aim(obs, params: EnvParams, goal_bonus: float = 0.0, advice: bool = False,
         theta=None, search: str = "grid", margin=None) -> jax.Array:
    m, p = obs[jnp.array([0, 2])], obs[jnp.array([4, 6])]
    advised = None
    if advice:  # the teacher's step searches the aim itself (if not given): one search for both
        ix, iy, theta = aimed.aimed_accel_levels(aimed.state_from_obs(obs), params, goal_bonus,
                                                 theta, search, margin)
        advised = ix * GRID_LEVELS + iy
    elif theta is None:
        theta = aimed.aim(p, params, goal_bonus, search, margin)
    return _plan_features(m, p, theta, params, advised)


def _line(obs, params: EnvParams) -> jax.Array:
    """The aim features of the strike along the puck-to-target line (closed form)."""
    m, p = obs[jnp.array([0, 2])], obs[jnp.array([4, 6])]
    to_target = _to_target(p, params)
    return _plan_features(m, p, jnp.arctan2(to_target[1], to_target[0]), params)


def _plan_features(m, p, theta, params: EnvParams, advised=None) -> jax.Array:
    """The contact normal of angle theta, the contact point and the run-up start relative to
    the mallet, the strike's y sign, and the advised grid action one-hot where given."""
    pos = params.x_max
    n, c, sign, start, _, _ = aimed.plan_axes(p, theta, params)
    parts = [n, (c - m) / pos, (start - m) / pos, sign[1:]]
    if advised is not None:
        parts.append(jax.nn.one_hot(advised, NUM_ACTIONS, dtype=jnp.float32))
    return jnp.concatenate(parts)


@partial(jax.jit, static_argnames=("kind", "goal_bonus", "search", "margin"))
def _one(obs, theta, params: EnvParams, kind: str, goal_bonus: float, search: str,
         margin=None) -> jax.Array:
    """The `kind` features of one observation [8] (`theta`: its aim, or None to search it), or
    of a history env's [14], its history after them.
    One jitted function for every feature set and params: a program that computes features
    in several places (acting, storing, evaluating) traces them once and reuses the jaxpr."""
    obs = jnp.asarray(obs, jnp.float32)
    # a history env's observation: its history (`env.state.history`) goes in scaled, after
    # the features of the paper's observation
    obs, hist = obs[:OBS_SIZE], obs[OBS_SIZE:]
    parts = [obs / obs_scale(params)]
    tail = [hist / history_scale(params)] if hist.shape[0] else []
    if kind != "raw":
        parts.append(_geom(obs, params))
    if kind == "line":
        parts.append(_line(obs, params))
    if kind == "learned_aim":
        parts.append(_plan_features(obs[jnp.array([0, 2])], obs[jnp.array([4, 6])], theta,
                                    params))
    if kind == "intercept":
        m = obs[jnp.array([0, 2])]
        p, theta, t = intercept.intercept(state_from_obs(obs), params, goal_bonus)
        steps = t / (params.dt * intercept.CANDIDATES)
        parts += [_plan_features(m, p, theta, params), steps[None]]
    if kind in ("aim", "advice"):
        parts.append(_aim(obs, params, goal_bonus, advice=kind == "advice", theta=theta,
                          search=search, margin=margin))
    return jnp.concatenate(parts + tail).astype(jnp.float32)


def feature_size(kind: str) -> int:
    """The width of the named feature set (read off its function's output shape)."""
    example = jax.ShapeDtypeStruct((OBS_SIZE,), jnp.float32)
    aim = jax.ShapeDtypeStruct((), jnp.float32) if kind == "learned_aim" else None
    return jax.eval_shape(make_features(kind, make_params("paper")), example, aim).shape[-1]


def make_features(kind: str, params: EnvParams, goal_bonus: float = 0.0,
                  aim_search: str = "grid", aim_margin=None):
    """`features(obs[..., 8], aim=None) -> [..., feature_size(kind)]` float32, for the named set.
    `goal_bonus` is the aim's (`gdqn_jax.teachers.aimed.aim`), so that the aim features show the
    aim of the teacher that guides (TrainConfig.aim_goal_bonus), and `aim_search` its search
    (TrainConfig.aim_search) with its margin `aim_margin` (rad; None: aimed.AIM_MARGIN,
    TrainConfig.aim_margin). `aim` ([...], the aim and
    advice sets only) is the contact-normal angle already searched for each observation's puck:
    the aim depends on the puck at rest alone, so a trainer searches it once per episode and
    passes it here rather than searching again at every step. None searches it."""
    if kind not in FEATURES:
        raise ValueError(f"features must be one of {', '.join(FEATURES)}, got {kind!r}")
    goal_bonus = float(goal_bonus)
    aimed.check_margin(aim_margin)
    # one float for every caller, so that programs passing None and the default share a trace
    margin = float(aimed.AIM_MARGIN if aim_margin is None else aim_margin)
    one = lambda obs, theta: _one(obs, theta, params, kind, goal_bonus, aim_search, margin)

    def features(obs, aim=None):
        obs = jnp.asarray(obs, jnp.float32)
        flat = obs.reshape(-1, obs.shape[-1])
        if aim is None:
            if kind == "learned_aim":
                raise ValueError("features 'learned_aim' take the learned aim (aim=...)")
            out = jax.vmap(lambda o: one(o, None))(flat)
        else:
            if kind not in AIMED:
                raise ValueError(f"features {kind!r} take no aim")
            out = jax.vmap(one)(flat, jnp.asarray(aim, jnp.float32).reshape(-1))
        return out.reshape(obs.shape[:-1] + (-1,))

    return features
