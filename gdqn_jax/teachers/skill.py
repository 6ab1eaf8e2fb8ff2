"""The teachers of the goal-conditioned task (`gdqn_jax.env.goals`): the aimed teacher flying the
skill of a goal, and the paper's teacher, which heads for the puck whatever the goal."""

from __future__ import annotations

import jax.numpy as jnp

from gdqn_jax.env.goals import GoalParams, GoalState, with_goal
from gdqn_jax.env.params import EnvParams
from gdqn_jax.env.state import EnvState
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.teachers import aimed, paper


def skill_teacher_action(state: EnvState, params: EnvParams, goal_bonus=0.0, theta=None):
    """The aimed teacher flying the skill of params' goal (`with_goal`): its aim
    (`aimed.skill_aim`) is the best strike of that skill under that goal's reward; `goal_bonus`
    > 0 prefers a goal to a near miss. `theta`: the episode's aim if already searched."""
    if theta is None:
        theta = aimed.skill_aim(state.puck_pos, params, goal_bonus)
    return aimed.aimed_teacher_action(state, params, goal_bonus, theta=theta)


def goal_teacher_action(state: GoalState, params: GoalParams, goal_bonus: float = 0.0,
                        theta=None) -> jnp.ndarray:
    """The skill teacher (`skill_teacher_action`) aiming at the episode's goal, at a state of
    the goal-conditioned env (`GoalStrikeEnv`)."""
    return skill_teacher_action(state.env, with_goal(params.env, state.goal, params.reward),
                                goal_bonus, theta)


def goal_paper_teacher_action(state: GoalState, params: GoalParams) -> jnp.ndarray:
    """The paper's teacher (Section 4.5) at a state of the goal-conditioned env: it heads for
    the puck whatever the goal."""
    return paper.teacher_action(state.env, params.env)


class SkillTeacherEnv(StrikeEnv):
    """The striking env whose `teacher_action` is the skill teacher of the goal its params carry:
    what the oracle's planner seeds its search with, for a (layout, goal) pair."""

    def __init__(self, preset: str = "paper", goal_bonus: float = 100.0):
        super().__init__(preset)
        self.goal_bonus = float(goal_bonus)

    def teacher_action(self, state: EnvState, params: EnvParams) -> jnp.ndarray:
        return skill_teacher_action(state, params, self.goal_bonus)
