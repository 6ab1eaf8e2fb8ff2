"""The privileged teacher: the intercepting teacher told the episode's world.

It reads the true env state, not the observation (no noise), and plans with the world's own
motor gain (a grid level of `max_accel * gain`, what the motor applies) and restitution. A
command delay of d steps is met by predicting the state d steps on, through the commands
already chosen and not yet applied (the world's queue), and planning from there: what it
chooses now is applied then.

It is a teacher for training only (a learner that copies it is imitation, and it needs the
world at run time), and the row that says how much of the oracle a planner reaches when its
model is right: docs/tasks-results.md.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from gdqn_jax.env.params import MAX_DELAY, EnvParams
from gdqn_jax.env.state import EnvState
from gdqn_jax.env.strike import transition
from gdqn_jax.teachers.intercept import intercept_teacher_action


def told_params(state: EnvState, params: EnvParams) -> EnvParams:
    """The params of the episode's world: its gain folded into max_accel, its restitution."""
    w = state.world
    return params.replace(max_accel=params.max_accel * w.gain, restitution=w.restitution)


def predicted_state(state: EnvState, params: EnvParams) -> EnvState:
    """The state after the world's delay, under the commands already queued for it (a state
    with no delay is itself), with no world: the nominal model of `told_params`."""
    w = state.world
    now = state.replace(world=w.replace(delay=jnp.zeros((), jnp.int32)))

    def ahead(j, s):  # step j applies the command chosen delay - j steps ago
        cmd = w.queue[jnp.clip(w.delay - 1 - j, 0, MAX_DELAY - 1)]
        s2 = transition(s, cmd, params)[0]
        return jax.tree.map(lambda a, b: jnp.where(j < w.delay, a, b), s2, s)

    return jax.lax.fori_loop(0, MAX_DELAY, ahead, now).replace(world=None)


@jax.jit
def privileged_action(state: EnvState, params: EnvParams, goal_bonus=0.0) -> jnp.ndarray:
    """The privileged teacher's grid action for a true env state (int32 in [0, 25)). A state
    with no world (the stationary task) is the nominal world: the intercepting teacher's
    action, which at rest is the aimed teacher's."""
    if state.world is None:
        return intercept_teacher_action(state, params, goal_bonus)
    return intercept_teacher_action(predicted_state(state, params),
                                    told_params(state, params), goal_bonus)
