"""The guidance policies: the paper's teacher (`paper`, Section 4.5), the aimed teacher and its
aim search (`aimed`), and the goal-conditioned task's skill teacher (`skill`). They depend on
the env core (`gdqn_jax.env`), which knows nothing of them."""

from __future__ import annotations

from gdqn_jax.env.goals import GoalStrikeEnv
from gdqn_jax.teachers import aimed, paper, skill
from gdqn_jax.teachers.aimed import aimed_teacher_action
from gdqn_jax.teachers.paper import teacher_action
from gdqn_jax.teachers.skill import (
    SkillTeacherEnv,
    goal_paper_teacher_action,
    goal_teacher_action,
    skill_teacher_action,
)


def teacher_for(env):
    """The default teacher of a pure env, (state, params) -> grid action: the skill teacher of
    a `SkillTeacherEnv` (at its goal bonus), the skill teacher at the episode's goal for a
    `GoalStrikeEnv`, and the paper's teacher for a `StrikeEnv`."""
    if isinstance(env, SkillTeacherEnv):
        return env.teacher_action
    if isinstance(env, GoalStrikeEnv):
        return goal_teacher_action
    return teacher_action


__all__ = [
    "SkillTeacherEnv",
    "aimed",
    "aimed_teacher_action",
    "goal_paper_teacher_action",
    "goal_teacher_action",
    "paper",
    "skill",
    "skill_teacher_action",
    "teacher_action",
    "teacher_for",
]
