"""Pure physics of one table: mallet kinematics, the mallet-puck impact and the puck's flight.

Nothing here knows about rewards or agents. Every function is written for one table and is
vmapped by its callers. All divisions are guarded so that degenerate cases (a zero velocity, a
zero-length normal, a restitution of 0 or 1) give finite numbers, never NaN.
"""

from __future__ import annotations

import jax.numpy as jnp
from flax import struct

from gdqn_jax.env.params import EnvParams

_TINY = 1e-12


def _safe(x):
    """x with zeros replaced by 1, for the denominator of a division whose result is masked."""
    return jnp.where(jnp.abs(x) > _TINY, x, 1.0)


def integrate(pos, vel, accel, params: EnvParams, gain=None):
    """One step of the paper's second-order model, eq. (dynamics), exactly as its matrix writes it.

    x' = x + T v,  v' = v + T a, with |a| <= max_accel and |v'| <= max_speed per axis.
    During the step the mallet moves at its old velocity `vel`, which is what the impact sees.
    A motor `gain` scales the clipped command (a weaker or stronger motor than the model's).
    """
    accel = jnp.clip(accel, -params.max_accel, params.max_accel)
    if gain is not None:
        accel = accel * gain
    new_pos = pos + params.dt * vel
    new_vel = jnp.clip(vel + params.dt * accel, -params.max_speed, params.max_speed)
    return new_pos, new_vel


def time_of_impact(rel_pos, rel_vel, contact_dist, horizon):
    """Earliest tau in [0, horizon] at which two discs moving linearly touch.

    rel_pos = p_puck - p_mallet at tau = 0, rel_vel = v_puck - v_mallet. Solves
    |rel_pos + rel_vel tau| = contact_dist. Discs already touching and approaching hit at tau = 0.
    Returns (hit: bool, tau: float); tau = horizon when there is no hit.
    """
    a = jnp.dot(rel_vel, rel_vel)
    b = jnp.dot(rel_pos, rel_vel)
    c = jnp.dot(rel_pos, rel_pos) - contact_dist**2
    disc = b * b - a * c
    approaching = b < 0.0
    # The smaller root in its cancellation-free form c / (-b + sqrt(disc)), valid while b < 0.
    denom = -b + jnp.sqrt(jnp.maximum(disc, 0.0))
    tau = jnp.where(c <= 0.0, 0.0, c / _safe(denom))
    hit = approaching & (disc >= 0.0) & (tau <= horizon)
    return hit, jnp.where(hit, tau, horizon)


def first_contact(m_pos, m_vel, p_pos, p_vel, contact_dist, horizon, params: EnvParams):
    """The earliest mallet-puck contact in [0, horizon]: the mallet moving linearly, the puck in
    free flight with its wall bounces.

    Within one step each axis of the puck bounces at most once (a step moves it far less than the
    table's width), so its path is at most three straight segments, cut at the two axes' wall
    times; each segment is a `time_of_impact` from the bodies' places at its start. A puck at rest
    has one segment, the whole step, and the same numbers as a lone `time_of_impact`.
    Returns (hit, tau, puck position and velocity at tau); tau = horizon when there is no hit.
    """
    lo, hi = params.puck_box
    v_safe = _safe(p_vel)
    to_wall = jnp.where(p_vel > _TINY, (hi - p_pos) / v_safe,
                        jnp.where(p_vel < -_TINY, (lo - p_pos) / v_safe, jnp.inf))
    to_wall = jnp.maximum(to_wall, 0.0)
    cuts = (0.0, jnp.minimum(jnp.min(to_wall), horizon), jnp.minimum(jnp.max(to_wall), horizon),
            horizon)
    hit, tau = jnp.bool_(False), horizon
    for k in (2, 1, 0):  # the latest segment first, so that an earlier hit overrides it
        start, end = cuts[k], cuts[k + 1]
        p_start, v_start = fly(p_pos, p_vel, start, params)
        hit_k, tau_k = time_of_impact(p_start - (m_pos + m_vel * start), v_start - m_vel,
                                      contact_dist, end - start)
        if k > 0:  # a segment of zero length (no bounce in this step) holds no contact
            hit_k = hit_k & (end > start)
        tau = jnp.where(hit_k, start + tau_k, tau)
        hit = hit | hit_k
    p_at, v_at = fly(p_pos, p_vel, tau, params)
    return hit, tau, p_at, v_at


def unit(normal):
    """normal / |normal|, and 0 (not NaN) for a zero-length normal."""
    return normal / jnp.maximum(jnp.linalg.norm(normal), _TINY)


def closing_speed(v_mallet, v_puck, normal):
    """The normal relative velocity at contact, (v_m - v_puck) . n, n the unit normal from mallet
    to puck: positive when the discs press together. A contact with a closing speed <= 0 (a
    tangent graze, or discs touching while they separate) transmits no impulse."""
    return jnp.dot(v_mallet - v_puck, unit(normal))


def impact(v_mallet, v_puck, normal, params: EnvParams):
    """Puck velocity after an instantaneous, frictionless hit by a driven (infinitely heavy) mallet.

    Ideal model (impact_model 0): v' = v + (1 + e) max(0, (v_m - v) . n) n, with n the unit normal
    from mallet to puck at contact. The authors' model (impact_model 1): v' = e |v_m| n.
    """
    n = unit(normal)
    closing = jnp.maximum(0.0, closing_speed(v_mallet, v_puck, normal))
    ideal = v_puck + (1.0 + params.restitution) * closing * n
    authors = params.restitution * jnp.linalg.norm(v_mallet) * n
    return jnp.where(params.impact_model == 1, authors, ideal)


def fly_1d(x, v, t, lo, hi, e):
    """Position, velocity and bounce count after time t of a point bouncing between lo and hi.

    Closed form: each bounce scales the speed by e, so the k-th leg (width hi - lo) takes
    (hi - lo) / (|v| e^k). With A the distance that would be travelled at the initial speed past
    the first bounce, measured in table widths, the bounce count k satisfies
    S(k-1) <= A < S(k), S(m) = sum_{j=1..m} e^-j = (e^-m - 1) / (1 - e), so
    k - 1 = floor(log1p(A (1 - e)) / -log e) (and floor(A) when e = 1).
    """
    e = jnp.clip(e, 1e-6, 1.0)  # e = 0 sticks to the wall; 1e-6 does the same without a log(0)
    width = jnp.maximum(hi - lo, _TINY)
    s = jnp.where(v >= 0.0, 1.0, -1.0)
    u = jnp.abs(v)
    moving = u > _TINY
    u_safe = jnp.where(moving, u, 1.0)
    far = jnp.where(s > 0, hi, lo)
    near = jnp.where(s > 0, lo, hi)
    t1 = jnp.abs(far - x) / u_safe
    before = (t < t1) | ~moving
    big_a = jnp.maximum(t - t1, 0.0) * u_safe / width
    elastic = e > 1.0 - 1e-6
    log_e = jnp.where(elastic, -1.0, jnp.log(e))
    m_inelastic = jnp.floor(jnp.log1p(big_a * (1.0 - e)) / -log_e)
    m = jnp.where(elastic, jnp.floor(big_a), m_inelastic)
    # expm1, not e^-m - 1: near e = 1 the difference cancels in float32 after a few bounces
    s_m = jnp.where(elastic, m, jnp.expm1(-m * log_e) / jnp.where(elastic, 1.0, 1.0 - e))
    k = m + 1.0
    decay = e**k
    frac = jnp.clip(decay * (big_a - s_m), 0.0, 1.0)
    odd = jnp.mod(k, 2.0) == 1.0
    x_after = jnp.where(odd, far - s * frac * width, near + s * frac * width)
    v_after = jnp.where(odd, -s, s) * u * decay
    x_t = jnp.where(before, x + v * t, x_after)
    v_t = jnp.where(before, v, v_after)
    bounces = jnp.where(before, 0, k).astype(jnp.int32)
    return x_t, v_t, bounces


def fly(pos, vel, t, params: EnvParams):
    """The puck's free flight for time t on the table, with restitution at every wall.

    The walls are axis-aligned, so a bounce off one pair reverses and scales only that axis's
    velocity and the two axes evolve independently.
    """
    lo, hi = params.puck_box
    x, vx, _ = fly_1d(pos[0], vel[0], t, lo[0], hi[0], params.wall_restitution)
    y, vy, _ = fly_1d(pos[1], vel[1], t, lo[1], hi[1], params.wall_restitution)
    return jnp.stack([x, y]), jnp.stack([vx, vy])


@struct.dataclass
class Crossing:
    """Where a free puck's centre reaches the opponent's goal line x = x_max - puck_radius."""

    crosses: jnp.ndarray  # bool: the puck moves towards the opponent's goal (v_x > 0)
    y: jnp.ndarray  # crossing y (0 where it does not cross)
    side_bounces: jnp.ndarray  # int: side-wall bounces before the crossing
    first_wall: jnp.ndarray  # +1 / -1: the side wall touched first (0 if none)
    time: jnp.ndarray  # flight time to the line (0 where it does not cross)


def goal_crossing(pos, vel, params: EnvParams) -> Crossing:
    """Follow the puck from (pos, vel) to the opponent's goal line, with side-wall bounces."""
    lo, hi = params.puck_box
    crosses = vel[0] > _TINY
    t_star = jnp.where(crosses, (hi[0] - pos[0]) / _safe(vel[0]), 0.0)
    y, _, bounces = fly_1d(pos[1], vel[1], t_star, lo[1], hi[1], params.wall_restitution)
    first = jnp.where(bounces > 0, jnp.sign(vel[1]), 0.0)
    return Crossing(
        crosses=crosses,
        y=jnp.where(crosses, y, 0.0),
        side_bounces=jnp.where(crosses, bounces, 0),
        first_wall=jnp.where(crosses, first, 0.0),
        time=t_star,
    )


def wall_time(pos, vel, new_pos, lo, hi, horizon):
    """Time at which a body moving linearly from pos (inside [lo, hi]) to new_pos leaves the box.

    Returns (left: bool, tau); tau = horizon + 1 when it stays inside. Leaving means strictly
    passing a bound, as in the authors' test (x < x_min + r, ...).
    """
    over = new_pos > hi
    under = new_pos < lo
    v_safe = _safe(vel)
    tau_axis = jnp.where(over, (hi - pos) / v_safe, jnp.where(under, (lo - pos) / v_safe, jnp.inf))
    tau = jnp.clip(jnp.min(tau_axis), 0.0, horizon + 1.0)
    left = jnp.any(over | under)
    return left, jnp.where(left, tau, horizon + 1.0)
