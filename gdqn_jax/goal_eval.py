"""The evaluation of a goal-conditioned striker (TrainConfig.goals): greedy episodes from the
(layout, goal) pairs of the shipped goal oracle's sets, per skill.

Per split ("eval", "validation") and skill the metrics are the mean return (and, from the
runner, its ratio to the per-goal oracle's mean, `optimality_goal_SPLIT_SKILL`), the rate of
goals scored with the goal's skill, and the median |y* - y_g| over the pairs the oracle scores
a goal on. The striking env's own columns (random and fixed layouts) are played at the fixed
goal (direct, y_g = 0), today's task.

The ruler depends on the run's reward setting (TaskConfig.goal_reward, `goals.GOAL_REWARDS`):
`PRESET_goals_SPLIT.json` was planned under the skill's reward (a direct goal's accuracy only
with no side wall first), `PRESET_goals_any_SPLIT.json` under the paper's any-path reward.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax.env.goals import SKILL_REWARD, SKILLS, skill_success, with_goal
from gdqn_jax.env.params import EnvParams
from gdqn_jax.env.rollout import rollout
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.oracle.results import (  # noqa: F401  (goal_layouts re-exported)
    entries,
    goal_layouts,
    goal_pairs,
    shipped_oracle,
)

GOAL_SPLITS = ("eval", "validation")
NUM_PER_SKILL = 64  # the pairs of each skill in each shipped set


def goal_columns() -> list[str]:
    """The metrics.csv columns a goal run adds."""
    return [f"{k}_goal_{split}_{skill}" for split in GOAL_SPLITS for skill in SKILLS
            for k in ("return", "success", "dy", "optimality")]


class GoalEvalSet(NamedTuple):
    xy: jax.Array  # [K, 2] the layouts of every pair, split after split
    goal: jax.Array  # [K, 2]
    scored: jax.Array  # [K] bool: the oracle scores a goal there (all True without an oracle)
    groups: tuple  # ((split, skill, start, stop), ...) the pairs of each split and skill


@functools.lru_cache(maxsize=8)
def shipped_goal_oracle(preset: str, split: str, reward="skill"):
    """The shipped goal oracle's content for a split under a reward setting
    (oracle/data/PRESET_`goal_layouts`.json), or None."""
    return shipped_oracle(preset, goal_layouts(split, reward))


def make_goal_eval_set(params: EnvParams, preset: str, plain: bool,
                       reward="skill") -> GoalEvalSet:
    """The pairs of both splits (`oracle.results.goal_pairs`, NUM_PER_SKILL layouts per skill),
    marked by the shipped oracle of the reward setting where `plain` (an unmodified preset) and
    a file is shipped."""
    xy, goal, scored, groups = [], [], [], []
    for split in GOAL_SPLITS:
        layouts, goals = goal_pairs(params, split, NUM_PER_SKILL)
        data = shipped_goal_oracle(preset, split, reward) if plain else None
        known = {} if data is None else entries(data)
        for skill in SKILLS:
            names = [n for n in layouts if n.endswith("/" + skill)]
            start = len(xy)
            for n in names:
                xy.append(layouts[n])
                goal.append(goals[n])
                scored.append(bool(known[n]["goal"]) if n in known else True)
            groups.append((split, skill, start, len(xy)))
    return GoalEvalSet(xy=jnp.asarray(xy, jnp.float32), goal=jnp.asarray(goal, jnp.float32),
                       scored=jnp.asarray(scored), groups=tuple(groups))


def goal_oracle_means(params: EnvParams, preset: str, plain: bool, reward="skill"
                      ) -> dict[tuple[str, str], float]:
    """(split, skill) -> the shipped oracle's mean best return (under the reward setting) over
    the pairs the evaluation plays (the first NUM_PER_SKILL of each skill); {} where no file
    applies."""
    if not plain:
        return {}
    out = {}
    for split in GOAL_SPLITS:
        data = shipped_goal_oracle(preset, split, reward)
        if data is None:
            continue
        known = entries(data)
        layouts, _ = goal_pairs(params, split, NUM_PER_SKILL)
        for skill in SKILLS:
            best = [known[n]["best_return"] for n in layouts if n.endswith("/" + skill)
                    and n in known]
            if best and len(best) == NUM_PER_SKILL:
                out[(split, skill)] = float(np.mean(best))
    return out


def goal_rollout(params: EnvParams, policy, max_steps: int, xy, goal, record=False,
                 reward_goal=None, reward=SKILL_REWARD):
    """One greedy episode of policy(obs [10]) from layout xy towards `goal` (the striking env
    under the goal's params and the reward setting `reward`, the goal appended to each
    observation); `reward_goal`, if given, is the goal the episode is scored against instead."""
    scored = goal if reward_goal is None else reward_goal
    return rollout(StrikeEnv(), with_goal(params, scored, reward), xy,
                   lambda obs: policy(jnp.concatenate([obs, goal])), max_steps, record=record)


def pair_outcomes(params: EnvParams, policy, xy, goal, reward_goal=None,
                  reward=SKILL_REWARD) -> dict:
    """Per pair of layouts xy [K, 2] and goals [K, 2], the greedy episode of policy(obs [10]):
    {"ret", "strike", "success" (a goal with the goal's skill), "cross_y", "first_wall",
    "dy" (|y* - y_g| of a strike that crosses the line, else NaN)}, each [K]. Jit-able.
    `reward_goal` [K, 2], if given, scores each episode against it, under the reward setting
    `reward` (`goal_rollout`)."""
    max_steps = int(params.max_steps_in_episode)
    scored = goal if reward_goal is None else reward_goal

    def one(xy, goal, scored):
        out = goal_rollout(params, policy, max_steps, xy, goal, record=True, reward_goal=scored,
                           reward=reward)
        traj = out.trajectory
        info = jax.tree.map(lambda x: x[jnp.argmax(traj.info["strike"] & traj.live)], traj.info)
        crossed = out.strike & info["crosses"]
        return {"ret": out.ret, "strike": out.strike,
                "success": out.strike & skill_success(info, goal),
                "cross_y": jnp.where(crossed, info["cross_y"], jnp.nan),
                "first_wall": jnp.where(out.strike, info["first_wall"], 0.0),
                "dy": jnp.where(crossed, jnp.abs(info["cross_y"] - goal[0]), jnp.nan)}

    return jax.vmap(one)(xy, goal, scored)


def group_metrics(outcomes: dict, scored, y_max) -> dict:
    """One group's return, skill-goal rate and median |y* - y_g| over the pairs the oracle
    scores (a missed or absent crossing counts as the farthest miss, 2 y_max, so a policy that
    rarely crosses the line is not credited with the few that do)."""
    dy = jnp.where(jnp.isnan(outcomes["dy"]), 2.0 * y_max, outcomes["dy"])
    return {"return": jnp.mean(outcomes["ret"]),
            "success": jnp.mean(outcomes["success"].astype(jnp.float32)),
            "dy": jnp.nanmedian(jnp.where(scored, dy, jnp.nan))}


def make_goal_evaluate(params: EnvParams, goal_set: GoalEvalSet, policy, reward=SKILL_REWARD):
    """`evaluate(net_params) -> {column: scalar}` over the goal set under the reward setting
    (jit-able; vmap for seeds)."""

    def evaluate(net_params):
        out = pair_outcomes(params, lambda obs: policy(net_params, obs), goal_set.xy,
                            goal_set.goal, reward=reward)
        cols = {}
        for split, skill, a, b in goal_set.groups:
            part = jax.tree.map(lambda x, a=a, b=b: x[a:b], out)
            for k, v in group_metrics(part, goal_set.scored[a:b], params.y_max).items():
                cols[f"{k}_goal_{split}_{skill}"] = v
        return cols

    return evaluate
