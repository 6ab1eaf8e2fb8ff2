"""Schedules as traced functions of counters: the epsilon ramp and the expanding target period.

Every argument may be a traced array, so one compiled training step serves a vmap over
hyper-parameters (start/end epsilon, first target period, expansion rate C_r, grow_every).
"""

import jax
import jax.numpy as jnp
from flax import struct

_INT32_MAX = jnp.iinfo(jnp.int32).max
_MAX_INTERVAL = 2.0**31 - 128  # the largest float32 below 2^31, so the int32 cast cannot overflow


def linear_epsilon(
    step: jax.Array | int,
    start: jax.Array | float,
    end: jax.Array | float,
    warmup_steps: jax.Array | int,
) -> jax.Array:
    """start -> end linearly over [0, warmup_steps], then constant end; warmup_steps <= 0 gives
    end from step 0. The authors' code: start 1, end 0.1, warmup 10,000 steps. float32."""
    step = jnp.asarray(step, jnp.float32)
    warmup = jnp.asarray(warmup_steps, jnp.float32)
    frac = jnp.clip(step / jnp.maximum(warmup, 1.0), 0.0, 1.0)
    ramp = start + frac * (jnp.asarray(end, jnp.float32) - start)
    return jnp.where(warmup > 0, ramp, end).astype(jnp.float32)


@struct.dataclass
class TargetSchedule:
    """State of the paper's expanding target-network period (Section 4, C <- C * C_r).

    period: float32, the current period C, kept unrounded so growth compounds exactly.
    next_copy: int32, the counter value at which the next copy happens.
    copies: int32, copies made so far.

    next_copy is an int32, not a float32: a step counter passes 2^24 (where float32 stops
    representing every integer) within about 110,000 episodes of 150 steps.
    """

    period: jax.Array
    next_copy: jax.Array
    copies: jax.Array


def _round_half_up(x: jax.Array) -> jax.Array:
    return jnp.floor(x + 0.5)


def _interval(period: jax.Array) -> jax.Array:
    """The period rounded to an int32 number of counter units, at least 1 and saturating."""
    return jnp.clip(_round_half_up(period), 1.0, _MAX_INTERVAL).astype(jnp.int32)


def target_init(first_period: jax.Array | float) -> TargetSchedule:
    """The first copy happens when the counter reaches round(first_period) (>= 1)."""
    period = jnp.asarray(first_period, jnp.float32)
    return TargetSchedule(period=period, next_copy=_interval(period), copies=jnp.int32(0))


def target_update(
    sched: TargetSchedule,
    counter: jax.Array | int,
    growth: jax.Array | float,
    grow_every: jax.Array | int,
    *,
    round_period: bool = False,
) -> tuple[TargetSchedule, jax.Array]:
    """Decide whether to copy the online weights into the target network at `counter`.

    `counter` counts whatever the caller chooses (learning updates, as in the paper's
    Algorithm 1, or episodes, as in the authors' code) and is compared with next_copy; it is the
    number of units completed so far, non-negative int32. When counter >= next_copy:

        copies += 1;  if copies % grow_every == 0: C <- C * growth;  next_copy <- counter + [C]

    where [C] is C rounded half up (at least 1), so from C = 10 with growth 1.2 the periods are
    10, 12, 14.4 -> 14, 17.28 -> 17, ... and the copies fall at 10, 22, 36, 53, 74, ...
    The period itself stays unrounded. `round_period=True` (static) instead stores the rounded
    value, C <- [C * growth], as the authors' code does (C = round(1.2 C)): 10, 12, 14, 17, 20,
    24, ... with copies at 10, 22, 36, 53, 73, 97, .... growth = 1 gives the fixed-period DQN.

    growth >= 1 and grow_every >= 1 are the caller's to ensure (they may be traced). Returns
    (new schedule, do_copy: bool scalar). The caller picks the target parameters on do_copy,
    e.g. with a `lax.cond` as the trainer does: in one seed's program it copies only when due,
    and under a vmap over seeds it becomes a select of the two, as `jnp.where` would be.
    """
    counter = jnp.asarray(counter, jnp.int32)
    do_copy = counter >= sched.next_copy
    copies = sched.copies + do_copy.astype(jnp.int32)
    grow = do_copy & (copies % jnp.maximum(jnp.asarray(grow_every, jnp.int32), 1) == 0)
    grown = sched.period * jnp.asarray(growth, jnp.float32)
    if round_period:
        grown = _round_half_up(grown)
    period = jnp.where(grow, grown, sched.period)
    # Saturate rather than overflow int32, which would wrap negative and copy on every call.
    interval = jnp.minimum(_interval(period), _INT32_MAX - counter)
    next_copy = jnp.where(do_copy, counter + interval, sched.next_copy)
    return TargetSchedule(period=period, next_copy=next_copy, copies=copies), do_copy


def fading_weight(step: jax.Array | int, weight: jax.Array | float,
                  fade_steps: jax.Array | float) -> jax.Array:
    """weight * max(0, 1 - step / fade_steps): an imitation weight that fades linearly to 0 at
    `fade_steps` env steps, so that the learner leans on its teacher early and on its own
    returns later; fade_steps <= 0 keeps `weight` (exactly) at every step. float32."""
    step = jnp.asarray(step, jnp.float32)
    fade = jnp.asarray(fade_steps, jnp.float32)
    weight = jnp.asarray(weight, jnp.float32)
    left = jnp.clip(1.0 - step / jnp.maximum(fade, 1.0), 0.0, 1.0)
    return jnp.where(fade > 0, weight * left, weight)
