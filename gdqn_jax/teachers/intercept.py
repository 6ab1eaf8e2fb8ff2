"""The intercepting teacher: the aimed teacher's strike, flown at where a moving puck will be.

The aimed teacher (`teachers.aimed`) plans for a puck at rest. For a moving puck this one
predicts the puck's free flight with the nominal model, its wall bounces included
(`physics.fly`), and chooses the strike time T among the next `CANDIDATES` steps: at each
candidate the puck is at p(T) moving at v(T), the aim there adds v(T) to the impact
(`aimed.aim(..., puck_vel=)`), and the aimed plan's time to go from the mallet's state is E(T)
(`aimed.time_to_go`). The strike is the earliest candidate the mallet can make, E(T) <= T plus
`SLACK` steps; where none can be made, the one it misses by least. It then flies the aimed
controller at p(T), re-planning every step from what it sees, so the prediction shortens as
the strike nears. A puck at rest has the same p, v and aim at every candidate: the
intercepting teacher is then the aimed teacher, action for action.

The earliest strike it can make, not the best-paying one: a later strike pays a larger time
penalty and gives a moving puck longer to get away or bounce where the nominal prediction
drifts. On the moving task's validation episodes, against the first oracle files, the
earliest feasible rule scored 0.85 of the oracle and the best-paying one 0.79; the first
version of this teacher (a fixed point T = E(p(T)), aiming as at rest) scored 0.69
(docs/tasks.md).

What it does not model, by design (it is the nominal-model baseline the learned strikers must
beat): the world's motor gain, restitution and command delay, and the observation noise (it
plans from the observation). `teachers.privileged` is the same teacher told the episode's
world. A prediction past the puck's escape over the centre line is cut at the last moment it
is still in the agent's half.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from gdqn_jax.env import physics
from gdqn_jax.env.params import GRID_LEVELS, EnvParams
from gdqn_jax.env.state import state_from_obs
from gdqn_jax.teachers.aimed import aimed_accel_levels, coarse_aim, refine_aim, time_to_go

CANDIDATES = 60  # strike times 0, 1, ..., 59 steps ahead (3 s at T = 0.05: any puck's run-up)
SLACK = 1.0  # steps a candidate's time to go may exceed its strike time and still be made


def escape_time(puck_pos, puck_vel, params: EnvParams) -> jnp.ndarray:
    """When a free puck's centre reaches x = -puck_radius moving away, the last place a mallet
    can still meet it squarely; inf for a puck not heading there."""
    toward = puck_vel[0] > 1e-12
    t = (-params.puck_radius - puck_pos[0]) / jnp.where(toward, puck_vel[0], 1.0)
    return jnp.where(toward, jnp.maximum(t, 0.0), jnp.inf)


def intercept(state, params: EnvParams, goal_bonus=0.0):
    """(p, theta, T): where the teacher will meet the puck, the aim there and when."""
    t_max = escape_time(state.puck_pos, state.puck_vel, params)
    times = jnp.minimum(jnp.arange(CANDIDATES, dtype=jnp.float32) * params.dt, t_max)

    # Each candidate is judged by the coarse search's aim (`aimed.aim`'s first pass); only the
    # chosen one is refined (its second pass): `aim`'s angle there, at 0.6 of the cost.
    def candidate(t):
        p, v = physics.fly(state.puck_pos, state.puck_vel, t, params)
        theta = coarse_aim(p, params, goal_bonus, puck_vel=v)
        return p, v, theta, time_to_go(state.replace(puck_pos=p), params, theta)

    p, v, theta, to_go = jax.vmap(candidate)(times)
    late = to_go - times
    made = late <= SLACK * params.dt
    k = jnp.where(jnp.any(made), jnp.argmax(made), jnp.argmin(late))
    fine = refine_aim(theta[k], p[k], params, goal_bonus, puck_vel=v[k])
    return p[k], fine, times[k]


@jax.jit
def intercept_teacher_action(state, params: EnvParams, goal_bonus=0.0) -> jnp.ndarray:
    """The intercepting teacher's grid action (int32 in [0, 25)) for an env state."""
    p, theta, _ = intercept(state, params, goal_bonus)
    at_rest = state.replace(puck_pos=p, puck_vel=jnp.zeros(2, jnp.float32))
    ix, iy, _ = aimed_accel_levels(at_rest, params, goal_bonus, theta)
    return (ix * GRID_LEVELS + iy).astype(jnp.int32)


def intercept_policy(params: EnvParams, goal_bonus=0.0):
    """The teacher as a policy of the observation alone (what it would see in a noisy world)."""
    return lambda obs: intercept_teacher_action(state_from_obs(obs), params, goal_bonus)
