"""An aimed guidance policy: come round behind the puck on a chosen line and drive through it.

The naive teacher of Section 4.5 heads for the puck and hits it wherever it arrives. This one
chooses the strike first and then flies it, closed-loop, on the 5x5 grid:

1. **The aim** (a function of the puck and the params only, so it stays fixed over the episode).
   For a candidate contact normal n (the puck leaves along n: it is at rest, so
   v' = (1 + e) max(0, v_m . n) n), the mallet touches the puck with its centre at
   c = p - (r_puck + r_mallet) n. The fastest mallet motion under per-axis speed limits is the
   diagonal one, v_m = (v_x, sign(n_y) v_y), each component as fast as the run-up room behind c
   allows (a run-up from rest at S_i over the distance d_i reaches min(v_max, ~sqrt(2 a d_i))).
   Each candidate is scored with the env's own reward (impact, flight with bounces, r_c + V^2 +
   r_d) minus the time penalty of the estimated steps from home, and the candidate whose worst
   score within +-`AIM_MARGIN` of its angle is the highest wins (a 1-degree search, then a
   0.05-degree one around the best). Bank shots come out of the same search, because the
   crossing is followed with its wall bounces. `goal_bonus` > 0 prefers goals to near misses.
2. **Two synchronised double integrators.** Each axis i must reach c_i at speed v_i* in its
   strike direction s_i, at the same instant as the other axis (then the mallet's centre is at c
   when it first touches the puck, and the normal is n). Per axis, a state is *ready* when full
   acceleration towards s_i from now on reaches c_i at no less than v_i* (minus a tolerance)
   without leaving the table; its time to go E_i is then that arrival time, computed on the
   discrete dynamics exactly (the sub-step crossing included). Otherwise E_i is the minimum time
   to come to rest at the run-up start S_i plus the run-up's own time.
3. **Each step**: the axis with the larger E_i (the critical one) takes the grid level that
   minimises its next E_i (full effort once ready). The other axis, when ready, takes the level
   whose next E_i is nearest the critical axis's next E_i, so the two arrival times agree to a
   fraction of a step; it waits rather than backing away (it never adds speed away from its
   strike direction). Not ready, it heads for its run-up start at its own best pace.

Everything is closed form or a fixed-length vectorised sum: pure jnp, jit- and vmap-safe.
"""

from __future__ import annotations

from functools import partial

import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax.env import physics, rewards
from gdqn_jax.env.params import GRID_LEVELS, EnvParams
from gdqn_jax.env.state import EnvState, state_from_obs  # noqa: F401

HORIZON = 64  # steps of the full-effort prediction (3.2 s at T = 0.05, beyond any run-up)
AIM_COARSE_STEP = float(np.deg2rad(1.0))  # candidate normal angles, first pass: 1 degree apart
# NumPy constants, not jnp arrays: were this module first imported (or reloaded) inside a trace,
# a jnp array built at import would be a tracer that leaks into every later trace.
AIM_COARSE = (np.arange(-70, 71) * AIM_COARSE_STEP).astype(np.float32)
AIM_FINE_STEP = float(np.deg2rad(0.05))  # second pass: +-2 degrees around the best
AIM_FINE = (np.arange(-40, 41) * AIM_FINE_STEP).astype(np.float32)
AIM_MARGIN = 0.012  # rad: the aim must still pay off with the normal turned by this much
WALL_MARGIN = 0.1  # fraction of max_speed * dt kept clear of the mallet box (paper: 0.05)
READY_TOL = 0.01  # fraction of max_speed the run-up may lose and still count as ready
COMMIT_FRACTION = 0.7  # an axis under way stays in its run-up down to this fraction of v_i*
OVERSHOOT = 20.0  # weight of the follower falling behind the critical axis, against staying ahead
RUNUP_SLACK = 0.25  # steps at v_max: an armed run-up reaches its speed this far before contact
RUNUP_EXTRA = 2.0  # run-up coast beyond the distance that reaches max_speed, in steps at v_max
_BIG = 1e6


def grid_levels(params: EnvParams) -> jnp.ndarray:
    """The per-axis acceleration levels of the grid, ascending."""
    return jnp.linspace(-1.0, 1.0, GRID_LEVELS) * params.max_accel


def run_up(x, v, c, lo, params: EnvParams):
    """Full acceleration in +x from (x, v) on the discrete dynamics, until the crossing of c.

    Everything in the frame where the strike direction is +x. The step k moves the body from x_k
    by T v_k (v_k the velocity entering the step), with v_{k+1} = min(v_max, v_k + T a_max).
    Returns (tau, v_arrive, ok, v_early): the sub-step time at which x = c is crossed moving
    forward, the velocity of that step (what the impact sees), whether the crossing happens
    within HORIZON steps with the body never behind lo (tau = _BIG where not), and the velocity
    of the step that crosses c - RUNUP_SLACK v_max T: a run-up judged by v_early reaches its
    speed a little before the contact, which leaves the other axis room to keep in step.
    """
    dt, vmax, amax = params.dt, params.max_speed, params.max_accel
    k = jnp.arange(HORIZON, dtype=jnp.float32)
    dv = dt * amax
    vk = jnp.maximum(jnp.minimum(vmax, v + k * dv), jnp.minimum(v, vmax))
    # x_k = x + T sum_{j<k} v_j in closed form: v + j dv up to the step ks that saturates.
    ks = jnp.clip(jnp.ceil((vmax - v) / dv), 0.0, HORIZON)
    kk = jnp.minimum(k, ks)
    xk = x + dt * (kk * v + dv * kk * (kk - 1.0) / 2.0 + (k - kk) * vmax)
    cross = (xk < c) & (xk + dt * vk >= c) & (vk > 0.0)
    first = jnp.argmax(cross)
    found = jnp.any(cross)
    v_arr = vk[first]
    tau = first * dt + (c - xk[first]) / jnp.where(v_arr > 0.0, v_arr, 1.0)
    lowest = jnp.min(jnp.where(k <= first, xk, jnp.inf))
    ok = found & (lowest >= lo)
    early = c - RUNUP_SLACK * vmax * dt
    v_early = vk[jnp.argmax((xk + dt * vk >= early) & (vk > 0.0))]
    v_early = jnp.minimum(v_early, v_arr)
    return jnp.where(ok, tau, _BIG), jnp.where(ok, v_arr, 0.0), ok, jnp.where(ok, v_early, 0.0)


def time_to_rest(x, v, target, params: EnvParams):
    """Minimum time of a continuous double integrator (|a| <= a_max, |v| <= v_max) from (x, v) to
    rest at target: bang(-coast)-bang."""
    amax, vmax = params.max_accel, params.max_speed
    e = target - x
    # Mirror so that the first arc accelerates towards +: the stopping point under full braking
    # is short of the target.
    flip = (e - v * jnp.abs(v) / (2.0 * amax)) < 0.0
    e = jnp.where(flip, -e, e)
    v = jnp.where(flip, -v, v)
    vp = jnp.sqrt(jnp.maximum(amax * e + 0.5 * v * v, 0.0))
    bang = (2.0 * vp - v) / amax
    coast = (vmax - v) / amax + vmax / amax + (e - (2.0 * vmax**2 - v * v) / (2.0 * amax)) / vmax
    return jnp.where(vp > vmax, coast, bang)


def braking_distance(u, params: EnvParams):
    """How far a body moving at speed u >= 0 still travels under full braking, on the discrete
    dynamics: T (K u - T a K (K - 1) / 2) with K = ceil(u / (T a)) steps; 0 for u <= 0."""
    dt, amax = params.dt, params.max_accel
    u = jnp.maximum(u, 0.0)
    k = jnp.ceil(u / (dt * amax) - 1e-6)
    return dt * (k * u - dt * amax * k * (k - 1.0) / 2.0)


def _runup_distance(params: EnvParams):
    """The distance from rest to max_speed under full acceleration (discrete), plus a short
    coast."""
    dt, vmax, amax = params.dt, params.max_speed, params.max_accel
    steps = jnp.ceil(vmax / (dt * amax))
    return dt * dt * amax * steps * (steps - 1.0) / 2.0 + RUNUP_EXTRA * vmax * dt


def _axis_box(params: EnvParams, fraction=1.0):
    """The mallet box less `fraction` of the wall margin (and a hair): run-up starts keep the
    whole margin, the safety guards none, so a start overshot by a grid step is still safe."""
    lo, hi = params.mallet_box
    margin = fraction * WALL_MARGIN * params.max_speed * params.dt + 1e-4 * params.max_speed
    return lo + margin, hi - margin


def plan_axes(puck_pos, theta, params: EnvParams):
    """Contact point, strike signs, run-up starts and (continuous) strike speeds of a normal."""
    n = jnp.stack([jnp.cos(theta), jnp.sin(theta)])
    c = puck_pos - (params.puck_radius + params.mallet_radius) * n
    sign = jnp.stack([jnp.float32(1.0), jnp.where(n[1] >= 0.0, 1.0, -1.0)])
    lo, hi = _axis_box(params)
    start = jnp.clip(c - sign * _runup_distance(params), lo, hi)
    room = jnp.maximum(sign * (c - start), 0.0)
    inside = jnp.all((c >= lo) & (c <= hi))
    return n, c, sign, start, room, inside


def _aim_score(puck_pos, theta, params: EnvParams, goal_bonus=0.0, precision=0.0,
               puck_vel=None):
    """Reward of the strike along normal angle theta at the speed its run-up room allows, minus
    the time penalty of the estimated steps from home; -_BIG if infeasible. `goal_bonus` is
    added where it is a goal (0: the env's reward alone). `puck_vel`: the puck's velocity at
    the contact (None: at rest), which the impulse law adds to the puck's departure."""
    n, c, sign, start, room, inside = plan_axes(puck_pos, theta, params)
    amax, vmax = params.max_accel, params.max_speed
    speed = jnp.minimum(vmax, jnp.sqrt(2.0 * amax * room))
    v_puck = jnp.zeros(2) if puck_vel is None else puck_vel
    v_after = physics.impact(sign * speed, v_puck, n, params)
    cross = physics.goal_crossing(puck_pos, v_after, params)
    # A goal by the aimed skill: for a bank shot (params.bank != 0), off that wall first.
    bonus = jnp.where(rewards.is_goal(cross, params) & rewards.path_ok(cross, params),
                      goal_bonus, 0.0)
    reward = rewards.strike_reward(v_after, puck_pos, cross, params) + bonus
    if precision:  # (a Python constant) each unit of |y* - y_g| costs this much
        reward = reward - precision * rewards.crossing_distance(cross, params)
    # Time from home: each axis to rest at its run-up start, then the run-up; an axis at home
    # already behind its start (strike frame) just runs up from there.
    runup_t = speed / amax + jnp.maximum(room - speed**2 / (2.0 * amax), 0.0) / vmax
    home = params.home
    ahead = sign * (start - home)
    go = jnp.where(ahead >= 0.0, ahead / vmax,
                   jax.vmap(time_to_rest, in_axes=(0, None, 0, None))(home, 0.0, start, params))
    steps = jnp.max(go + runup_t) / params.dt
    return jnp.where(inside & (n[0] > 0.0), reward - params.time_penalty * steps, -_BIG)


def _robust_scores(thetas, spacing, puck_pos, params: EnvParams, goal_bonus, precision=0.0,
                   margin=None, puck_vel=None):
    """Each angle's worst score within +-margin rad (a Python float; None: AIM_MARGIN, read when
    traced), `thetas` evenly spaced by `spacing`; `puck_vel` as `_aim_score`'s."""
    score = jax.vmap(_aim_score, in_axes=(None, 0, None, None, None, None))(
        puck_pos, thetas, params, goal_bonus, precision, puck_vel)
    half = max(1, int(round((AIM_MARGIN if margin is None else margin) / spacing)))
    return jax.lax.reduce_window(score, jnp.inf, jax.lax.min, (2 * half + 1,), (1,),
                                 [(half, half)])


def _robust_best(thetas, spacing, puck_pos, params: EnvParams, goal_bonus, margin=None,
                 puck_vel=None):
    """The angle of `thetas` (evenly spaced by `spacing` rad) whose worst score within
    +-margin is the highest: a strike that still pays off with the normal turned a little."""
    thetas = jnp.asarray(thetas, jnp.float32)
    return thetas[jnp.argmax(_robust_scores(thetas, spacing, puck_pos, params, goal_bonus,
                                            margin=margin, puck_vel=puck_vel))]


def coarse_aim(puck_pos, params: EnvParams, goal_bonus=0.0, margin=None, puck_vel=None):
    """`aim`'s first pass ("grid" search): the best angle on the 1-degree grid."""
    return _robust_best(jnp.asarray(AIM_COARSE), AIM_COARSE_STEP, puck_pos, params, goal_bonus,
                        margin, puck_vel)


def refine_aim(theta, puck_pos, params: EnvParams, goal_bonus=0.0, margin=None, puck_vel=None):
    """`aim`'s second pass: the best angle within +-2 degrees of theta, 0.05 degrees apart."""
    return _robust_best(theta + jnp.asarray(AIM_FINE), AIM_FINE_STEP, puck_pos, params,
                        goal_bonus, margin, puck_vel)


def strike_mode(puck_pos, theta, params: EnvParams):
    """0: straight at the goal line; 1: off the +y wall first; 2: off the -y wall first. Where
    the puck's straight path along normal angle theta (it leaves a puck at rest along the
    normal) meets the goal line's x, in the unfolded table: within the walls, or past one."""
    wall = params.y_max - params.puck_radius
    y = puck_pos[1] + jnp.tan(theta) * (params.x_max - puck_pos[0])
    return jnp.where(y > wall, 1, jnp.where(y < -wall, 2, 0))


def bank_mode(bank) -> jax.Array:
    """The strike mode (`strike_mode`'s code) a bank code asks for: 0 for a direct target (0)
    and a straight one (`rewards.STRAIGHT`), 1 for a bank off +y (+1), 2 for one off -y (-1)."""
    bank = jnp.asarray(bank)
    return jnp.where((bank == 0) | (bank == rewards.STRAIGHT), 0,
                     jnp.where(bank > 0, 1, 2)).astype(jnp.int32)


AIM_SEARCHES = ("grid", "modes")


def margin_ok(margin) -> bool:
    """A search margin is a positive number of radians (a Python number, not a bool)."""
    return isinstance(margin, int | float) and not isinstance(margin, bool) and margin > 0.0


def check_margin(margin) -> None:
    """ValueError naming the aim margin unless it is None (AIM_MARGIN) or `margin_ok`."""
    if margin is not None and not margin_ok(margin):
        raise ValueError(f"aim margin must be a positive number of radians, got {margin!r}")


# The searches and the controller are jitted functions of (puck or state, params, ...): a program
# that runs the teacher or the aim features in several places (acting, storing, evaluating),
# and every program of a process, trace each once and reuse its jaxpr, rather than re-tracing
# some thousand jnp operations per call site (XLA inlines the calls).
@partial(jax.jit, static_argnames=("search", "margin"))
def aim(puck_pos, params: EnvParams, goal_bonus=0.0, search="grid", margin=None,
        puck_vel=None):
    """The chosen contact normal angle for a puck at rest at puck_pos (coarse then fine search).
    A positive `goal_bonus` prefers a goal to a harder near miss worth up to that much more.

    `search`: "grid" refines the coarse search's best angle. "modes" refines the coarse best
    of each strike mode (`strike_mode`: direct, off +y, off -y) and keeps the best refined one.
    Where two modes score alike (a bank off either wall for a puck near the centre line), the
    coarse grid's 1-degree steps decide "grid"'s choice by how each mode's best angle falls
    between them, so its choice flips from one puck position to the next; "modes" compares
    them at the fine search's 0.05 degrees, so the aim is a piecewise smooth function of the
    puck, one a network can learn (docs/notes/learning-study.md, round 6).

    `margin` (rad, a Python float; None: AIM_MARGIN): each candidate is scored by its worst
    score within +-margin, a margin against the impact model's error. The controller flies its
    aim more precisely than the default allows for (docs/notes/learning-study.md, round 8).

    `puck_vel`: the puck's velocity at the contact, for a moving puck met on its path (the
    intercepting teacher's; None: at rest, and the program is the one the aim always had)."""
    if search not in AIM_SEARCHES:
        raise ValueError(f"aim search must be one of {AIM_SEARCHES}, got {search!r}")
    check_margin(margin)
    coarse = jnp.asarray(AIM_COARSE)
    if search == "grid":
        best = coarse_aim(puck_pos, params, goal_bonus, margin, puck_vel)
        return refine_aim(best, puck_pos, params, goal_bonus, margin, puck_vel)
    worst = _robust_scores(coarse, AIM_COARSE_STEP, puck_pos, params, goal_bonus, margin=margin,
                           puck_vel=puck_vel)
    mode = strike_mode(puck_pos, coarse, params)

    def refine(k):  # a mode with no feasible coarse angle refines the -_BIG one and loses
        start = coarse[jnp.argmax(jnp.where(mode == k, worst, -jnp.inf))]
        fine = start + jnp.asarray(AIM_FINE)
        score = _robust_scores(fine, AIM_FINE_STEP, puck_pos, params, goal_bonus, margin=margin,
                               puck_vel=puck_vel)
        i = jnp.argmax(score)
        return fine[i], score[i]

    angles, scores = jax.vmap(refine)(jnp.arange(3))
    return angles[jnp.argmax(scores)]


SKILL_PRECISION = 60.0  # return per unit of |y* - y_g| the skill teacher's aim gives up


@partial(jax.jit, static_argnames=("precision", "margin"))
def skill_aim(puck_pos, params: EnvParams, goal_bonus=0.0, precision=SKILL_PRECISION,
              margin=None):
    """The aim restricted to the strike mode of params.bank (`strike_mode`: 0 straight at the
    line, +1 off the +y wall, -1 off the -y wall): the coarse best angle of that mode, refined.
    The paper's reward pays a direct target's r_d whatever the puck's path, so `aim` often
    banks a direct shot; the goal-conditioned task's skills (env/goals.py) fly their own mode.
    The reward's accuracy term is flat within the window w of the target, so each unit of
    |y* - y_g| also costs `precision`: of the strikes that pay alike, the one on the target.
    `margin`: as `aim`'s."""
    check_margin(margin)
    coarse = jnp.asarray(AIM_COARSE)
    worst = _robust_scores(coarse, AIM_COARSE_STEP, puck_pos, params, goal_bonus, precision,
                           margin)
    want = bank_mode(params.bank)
    start = coarse[jnp.argmax(jnp.where(strike_mode(puck_pos, coarse, params) == want, worst,
                                        -jnp.inf))]
    fine = start + jnp.asarray(AIM_FINE)
    return fine[jnp.argmax(_robust_scores(fine, AIM_FINE_STEP, puck_pos, params, goal_bonus,
                                          precision, margin))]


def _axis_eval(x, v, c, start, sign, v_star, runup_t, lo, hi, params: EnvParams):
    """Time to go E and readiness of one axis state (raw frame), for the target (c, v_star)."""
    back = jnp.where(sign > 0, lo, -hi)  # the wall behind, in the strike frame
    tau, v_arr, ok, v_early = run_up(sign * x, sign * v, sign * c, back, params)
    armed = ok & (v_early >= v_star - READY_TOL * params.max_speed)
    # Already under way (moving forward): a slower run-up still counts, so that an axis that
    # gave up some speed to keep in step with the other one stays in its run-up.
    going = ok & (v_arr >= COMMIT_FRACTION * v_star) & (sign * v > 0.0)
    rest = time_to_rest(x, v, start, params) + runup_t
    return tau, armed, going, rest


def _targets(puck_pos, theta, params: EnvParams):
    """What each axis flies to for the normal theta: the contact point c, the strike signs, the
    run-up starts, the strike speeds v* and run-up times of a run-up from rest at each start (on
    the discrete dynamics), and the mallet box the axes keep to."""
    _, c, sign, start, _, _ = plan_axes(puck_pos, theta, params)
    lo, hi = _axis_box(params, 0.0)
    back = jnp.where(sign > 0, lo, -hi)
    runup_t, _, _, v_star = jax.vmap(run_up, in_axes=(0, None, 0, 0, None))(
        sign * start, 0.0, sign * c, back - 1.0, params
    )
    return c, sign, start, v_star, runup_t, lo, hi


def time_to_go(state, params: EnvParams, theta) -> jnp.ndarray:
    """The aimed plan's time until the strike along theta, from the mallet's state: the larger
    of the two axes' times to go (the critical axis's), as the controller reckons them."""
    c, sign, start, v_star, runup_t, lo, hi = _targets(state.puck_pos, theta, params)

    def axis(i):
        tau, armed, going, rest = _axis_eval(state.mallet_pos[i], state.mallet_vel[i], c[i],
                                             start[i], sign[i], v_star[i], runup_t[i], lo[i],
                                             hi[i], params)
        return jnp.where(armed | going, tau, rest)

    return jnp.maximum(axis(0), axis(1))


@partial(jax.jit, static_argnames=("search", "margin"))
def aimed_accel_levels(state, params: EnvParams, goal_bonus=0.0, theta=None, search="grid",
                       margin=None):
    """(ix, iy): the grid level indices of the aimed teacher's action, and the plan's angle.
    `theta`, when given, is the aim already chosen for this puck (`aim(state.puck_pos, ...)`,
    fixed over an episode, so a caller can search it once at reset); None searches it here,
    with `aim`'s `search` and `margin`."""
    if theta is None:
        theta = aim(state.puck_pos, params, goal_bonus, search, margin)
    c, sign, start, v_star, runup_t, lo, hi = _targets(state.puck_pos, theta, params)
    back = jnp.where(sign > 0, lo, -hi)
    dt, vmax = params.dt, params.max_speed
    levels = grid_levels(params)
    pos, vel = state.mallet_pos, state.mallet_vel

    def axis(i):
        tau, armed, going, rest = _axis_eval(pos[i], vel[i], c[i], start[i], sign[i],
                                             v_star[i], runup_t[i], lo[i], hi[i], params)
        ready_now = armed | going
        now = jnp.where(ready_now, tau, rest)
        x1 = pos[i] + dt * vel[i]
        v1 = jnp.clip(vel[i] + dt * levels, -vmax, vmax)
        tau1, armed1, going1, rest1 = jax.vmap(_axis_eval, in_axes=(None, 0) + (None,) * 8)(
            x1, v1, c[i], start[i], sign[i], v_star[i], runup_t[i], lo[i], hi[i], params
        )
        # A slower run-up counts only for an axis already in its run-up: one still getting into
        # position must reach its full run-up start first.
        nxt = jnp.where(armed1 | (going1 & ready_now), tau1, rest1) + dt
        # Safe: the wall behind can still be avoided (full effort forward stops short of it).
        sv1, sx1 = sign[i] * v1, sign[i] * x1
        brake = braking_distance(-sv1, params)
        safe = (sx1 - brake) >= back[i]
        # Never add speed away from the strike direction while waiting.
        sv0 = sign[i] * vel[i]
        backing = sv1 < jnp.minimum(sv0, 0.0) - 1e-6
        effort = sign[i] * levels / params.max_accel  # prefer full effort on ties
        return now, ready_now, nxt, safe, backing, effort

    ex, rx, nx, sx, bx, fx = axis(0)
    ey, ry, ny, sy, by, fy = axis(1)

    def best_own(nxt, safe, effort):
        return jnp.argmin(nxt + _BIG * ~safe - 1e-6 * effort)

    def follow(nxt, safe, backing, effort, target):
        # Falling behind the critical axis would make it the follower in turn: each would
        # give up speed for the other. Stay ahead, closing the gap as far as a level allows.
        gap = nxt - target
        cost = jnp.where(gap > 0.0, OVERSHOOT * gap, -gap)
        cost = cost + _BIG * ~safe + 1e3 * backing - 1e-7 * effort
        return jnp.argmin(cost)

    x_crit = ex >= ey
    # Critical axis: its own fastest level.
    ix_own = best_own(nx, sx, fx)
    iy_own = best_own(ny, sy, fy)
    # The other axis: match the critical axis's next time to go, when it is ready.
    iy_follow = follow(ny, sy, by, fy, nx[ix_own])
    ix_follow = follow(nx, sx, bx, fx, ny[iy_own])
    ix = jnp.where(x_crit | ~rx, ix_own, ix_follow)
    iy = jnp.where(~x_crit | ~ry, iy_own, iy_follow)
    return ix, iy, theta


def aimed_teacher_action(state, params: EnvParams, goal_bonus=0.0, theta=None,
                         search="grid", margin=None) -> jnp.ndarray:
    """The aimed teacher's grid action (int32 in [0, 25)) for an env state. With the default
    `goal_bonus` = 0 it aims for the env's reward; a positive one trades reward for goals.
    `theta`: the episode's aim, if already searched (see `aimed_accel_levels`); `search` and
    `margin`: how to search it otherwise (`aim`)."""
    ix, iy, _ = aimed_accel_levels(state, params, goal_bonus, theta, search, margin)
    return (ix * GRID_LEVELS + iy).astype(jnp.int32)
