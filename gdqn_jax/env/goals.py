"""The goal-conditioned striking task: each episode draws its goal, a skill and a target point.

A goal is g = [y_g, bank] (float32 [2]): the target point y_g on the opponent's goal line and
the skill, as EnvParams.bank codes it: 0 a direct shot, +1 a bank off the wall at y = +y_max,
-1 a bank off the wall at y = -y_max. The paper's reward already measures a strike against
(EnvParams.target_y, EnvParams.bank), so an episode with goal g is the striking env under
`with_goal(params, g, reward)`: the same physics, the same reward terms, the same teachers and
oracle. The goal lives in the state and in the observation.

The reward pays the skill (GoalParams.reward, GOAL_REWARDS): under "skill", the default, a
goal's accuracy term counts only when the puck takes the goal's path, no side wall before the
line for a direct goal (EnvParams.bank = rewards.STRAIGHT) and its own wall first for a bank.
Under "any", the paper's, a direct goal's accuracy counts whatever the path; the fixed goal
(direct, 0) is then today's striking env with the goal appended to its observation, bit for
bit. A bank's reward is the same under both.

    env = GoalStrikeEnv()
    params = env.default_params                       # GoalParams(env=EnvParams, goals=...)
    params = params.replace(goals=goal_distribution(params.env, "uniform"))
    obs, state = env.reset(key, params)               # obs [10] = the paper's 8, then g
    obs, state, r, terminated, truncated, info = env.step(key, state, 12, params)
    info["achieved_goal"]                             # [y*, first wall] of the strike

The achieved goal of a strike is where the puck crosses the goal line, y*, and the side wall
it touches first (0 for none), in the goal's own coding: what `compute_reward` needs, with the
strike's impulse (info), to price the strike under any other goal (hindsight relabelling).
A step without a strike achieves [0, 0] and pays -r_time whatever the goal.
"""

from __future__ import annotations

from collections.abc import Sequence

import chex
import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from gdqn_jax.env import actions, physics, rewards
from gdqn_jax.env.params import NUM_ACTIONS, OBS_SIZE, EnvParams, make_params
from gdqn_jax.env.rewards import STRAIGHT
from gdqn_jax.env.state import EnvState, observation, sample_layout, state_at
from gdqn_jax.env.strike import transition

SKILLS = ("direct", "bank_plus", "bank_minus")  # EnvParams.bank 0, +1, -1
SKILL_BANK = (0.0, 1.0, -1.0)
GOAL_SIZE = 2
GOAL_OBS_SIZE = OBS_SIZE + GOAL_SIZE
GOAL_KINDS = ("fixed", "uniform", "skill")
# What a goal's accuracy term pays for (GoalParams.reward is the index): only the goal's skill's
# path ("skill": a direct goal with no side wall before the line, a bank off its own wall first),
# or, for a direct goal, any path (the paper's reward; banks pay their own wall's path either way).
GOAL_REWARDS = ("skill", "any")
SKILL_REWARD, ANY_PATH = 0, 1


@struct.dataclass
class GoalDistribution:
    """Where the goals of episodes come from (traced, so it vmaps): a skill drawn with
    probabilities `probs` [3] (in SKILLS' order), then y_g uniform in [y_lo, y_hi] of that skill
    (each [3]; y_lo = y_hi is a fixed target)."""

    probs: jnp.ndarray
    y_lo: jnp.ndarray
    y_hi: jnp.ndarray


@struct.dataclass
class GoalParams:
    """The goal-conditioned env's params: the striking env's and the goals' distribution."""

    env: EnvParams
    goals: GoalDistribution
    reward: jnp.ndarray = SKILL_REWARD  # an index of GOAL_REWARDS (`reward_code`)


@struct.dataclass
class GoalState:
    """One table's state and its episode's goal [y_g, bank]."""

    env: EnvState
    goal: jnp.ndarray


def scoring_band(params: EnvParams) -> float:
    """The half-width of the goal mouth's scoring band: the puck's centre crosses the line within
    |y| <= goal_half_width - puck_radius for a clean goal (`rewards.is_goal`), so a target there
    is one a strike can score. Host side (concrete params)."""
    return float(params.goal_half_width) - float(params.puck_radius)


def _index_of(value, names: tuple, what: str) -> int:
    """The index in `names` of a name (or of an index); ValueError naming it otherwise."""
    if isinstance(value, (int, np.integer)) and not isinstance(value, bool):
        if 0 <= int(value) < len(names):
            return int(value)
    elif isinstance(value, str) and value in names:
        return names.index(value)
    raise ValueError(f"unknown {what} {value!r}; choose one of {list(names)}")


def reward_code(name) -> int:
    """The index in GOAL_REWARDS of a reward setting's name (or index); ValueError naming it."""
    return _index_of(name, GOAL_REWARDS, "goal reward")


def goal_params(env: EnvParams, goals: GoalDistribution, reward="skill") -> GoalParams:
    """The goal env's params: the striking env's, the goals' distribution and the reward setting
    (a name or index of GOAL_REWARDS; ValueError naming an unknown one)."""
    return GoalParams(env=env, goals=goals, reward=jnp.int32(reward_code(reward)))


def skill_index(skill) -> int:
    """The index in SKILLS of a skill name (or of an index); ValueError naming it otherwise."""
    return _index_of(skill, SKILLS, "skill")


def check_goal(goal, params: EnvParams) -> np.ndarray:
    """A goal [y_g, bank] as float32 [2]; ValueError unless y_g lies in the scoring band and bank
    is 0, +1 or -1. A (skill name, y_g) pair is accepted too."""
    if (isinstance(goal, (tuple, list)) and len(goal) == 2 and isinstance(goal[0], str)):
        goal = (goal[1], SKILL_BANK[skill_index(goal[0])])
    try:
        g = np.asarray(goal, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"goal {goal!r}: expected [y_g, bank] or (skill, y_g)") from None
    if g.shape != (GOAL_SIZE,) or not np.all(np.isfinite(g)):
        raise ValueError(f"goal {goal!r}: expected two finite numbers [y_g, bank], got shape "
                         f"{g.shape}")
    band = scoring_band(params)
    if abs(g[0]) > band + 1e-6:
        raise ValueError(f"goal y_g = {g[0]:g} lies outside the goal mouth's scoring band "
                         f"|y| <= {band:g} (goal_half_width - puck_radius)")
    if g[1] not in SKILL_BANK:
        raise ValueError(f"goal bank = {g[1]:g}: must be 0 (direct), +1 or -1 (a side wall)")
    return g.astype(np.float32)


def goal_distribution(params: EnvParams, kind: str = "fixed", *, skill="direct",
                      y: float = 0.0, skills: Sequence = SKILLS) -> GoalDistribution:
    """A distribution of goals, checked on the host (ValueError naming what is wrong).

    kind "fixed": always (skill, y) (default: direct at the centre, today's env).
    kind "uniform": each of `skills` equally likely, y_g uniform over the scoring band.
    kind "skill": the one `skill`, y_g uniform over the scoring band.
    """
    if kind not in GOAL_KINDS:
        raise ValueError(f"unknown goal distribution {kind!r}; choose one of {list(GOAL_KINDS)}")
    band = scoring_band(params)
    if kind == "fixed":
        s = skill_index(skill)
        y = float(check_goal([y, SKILL_BANK[s]], params)[0])
        probs = np.eye(3)[s]
        lo = hi = np.full(3, y)
    else:
        chosen = [skill_index(skill)] if kind == "skill" else [skill_index(k) for k in skills]
        if not chosen:
            raise ValueError("goal distribution 'uniform': `skills` is empty")
        probs = np.bincount(chosen, minlength=3) / len(chosen)
        lo, hi = np.full(3, -band), np.full(3, band)
    return GoalDistribution(probs=jnp.asarray(probs, jnp.float32),
                            y_lo=jnp.asarray(lo, jnp.float32), y_hi=jnp.asarray(hi, jnp.float32))


def parse_goals(spec: str, params: EnvParams) -> GoalDistribution:
    """A distribution from its command-line spelling: "fixed" (direct at 0), "fixed:SKILL:Y",
    "uniform", "uniform:SKILL,SKILL" or "skill:SKILL". ValueError naming a bad part."""
    if not isinstance(spec, str) or not spec:
        raise ValueError(f"goal distribution {spec!r}: expected e.g. 'uniform' or 'skill:direct'")
    kind, _, rest = spec.partition(":")
    if kind == "fixed":
        if not rest:
            return goal_distribution(params, "fixed")
        skill, _, y = rest.partition(":")
        try:
            y_val = float(y) if y else 0.0
        except ValueError:
            raise ValueError(f"goal distribution {spec!r}: target {y!r} is not a number") from None
        return goal_distribution(params, "fixed", skill=skill, y=y_val)
    if kind == "uniform":
        return goal_distribution(params, "uniform",
                                 skills=tuple(rest.split(",")) if rest else SKILLS)
    if kind == "skill":
        return goal_distribution(params, "skill", skill=rest)
    raise ValueError(f"unknown goal distribution {kind!r} in {spec!r}; choose one of "
                     f"{list(GOAL_KINDS)}")


def validate_goals(goals: GoalDistribution, params: EnvParams) -> GoalDistribution:
    """Check a hand-built distribution on the host; ValueError naming the bad field."""
    probs, lo, hi = (np.asarray(a, np.float64) for a in (goals.probs, goals.y_lo, goals.y_hi))
    for name, a in (("probs", probs), ("y_lo", lo), ("y_hi", hi)):
        if a.shape != (3,) or not np.all(np.isfinite(a)):
            raise ValueError(f"GoalDistribution.{name} = {a.tolist()!r}: expected 3 finite "
                             f"numbers, one per skill {list(SKILLS)}")
    if np.any(probs < 0) or abs(probs.sum() - 1.0) > 1e-5:
        raise ValueError(f"GoalDistribution.probs = {probs.tolist()!r}: must be non-negative "
                         f"and sum to 1")
    band = scoring_band(params)
    if np.any(lo > hi):
        raise ValueError(f"GoalDistribution.y_lo = {lo.tolist()!r} exceeds y_hi = {hi.tolist()!r}")
    if np.any(np.abs(np.concatenate([lo, hi])) > band + 1e-6):
        raise ValueError(f"GoalDistribution targets [{lo.tolist()}, {hi.tolist()}] leave the "
                         f"goal mouth's scoring band |y| <= {band:g}")
    return goals


def with_goal(params: EnvParams, goal, reward=SKILL_REWARD) -> EnvParams:
    """The striking env's params whose reward measures strikes against goal [y_g, bank] under
    the reward setting `reward` (an index of GOAL_REWARDS; traced is fine): a direct goal's
    bank is coded rewards.STRAIGHT under "skill", 0 (any path) under "any"."""
    goal = jnp.asarray(goal, jnp.float32)
    straight = (goal[1] == 0) & (jnp.asarray(reward) == SKILL_REWARD)
    return params.replace(target_y=goal[0], bank=jnp.where(straight, jnp.float32(STRAIGHT),
                                                           goal[1]))


def sample_goal(key, goals: GoalDistribution) -> jnp.ndarray:
    """One goal [y_g, bank] drawn from the distribution."""
    k_skill, k_y = jax.random.split(key)
    s = jax.random.categorical(k_skill, jnp.log(goals.probs))
    u = jax.random.uniform(k_y)
    y = goals.y_lo[s] + u * (goals.y_hi[s] - goals.y_lo[s])
    return jnp.stack([y, jnp.asarray(SKILL_BANK, jnp.float32)[s]])


def goal_observation(state: GoalState) -> jnp.ndarray:
    """[m_x, m_vx, m_y, m_vy, p_x, p_vx, p_y, p_vy, y_g, bank] (float32 [10])."""
    return jnp.concatenate([observation(state.env), state.goal.astype(jnp.float32)])


def achieved_goal(info) -> jnp.ndarray:
    """[y*, first wall] of a step's strike (from its info); [0, 0] without one."""
    return jnp.stack([info["cross_y"], info["first_wall"]]).astype(jnp.float32)


def goal_reward(achieved, desired, strike, crosses, puck_vel_after, strike_pos,
                params: EnvParams, reward=SKILL_REWARD) -> jnp.ndarray:
    """The step reward of a transition had its goal been `desired` ([y_g, bank]): the paper's
    R = r_c + sign(V) V^2 + r_d at a strike (V towards desired's target point, r_d from the
    achieved crossing y* and first wall, paid only on the path `reward` asks for, `with_goal`),
    minus r_time. One transition; vmap it for a batch."""
    p = with_goal(params, desired, reward)
    cross = physics.Crossing(crosses=jnp.asarray(crosses, bool), y=achieved[0],
                             side_bounces=jnp.int32(0), first_wall=achieved[1],
                             time=jnp.float32(0.0))
    return rewards.step_reward(jnp.asarray(strike, bool), puck_vel_after, strike_pos, cross, p)


def skill_success(info, goal) -> jnp.ndarray:
    """A goal scored with the goal's skill: a clean goal whose path touches the goal's wall
    first (a bank), or no side wall before the line (direct)."""
    return info["goal"] & (info["first_wall"] == goal[1])


class GoalStrikeEnv:
    """The goal-conditioned striking env, gymnax style: pure functions of one table, with
    params = GoalParams. Its observation is the paper's 8 numbers and the goal [y_g, bank]."""

    num_actions = NUM_ACTIONS
    obs_size = GOAL_OBS_SIZE

    def __init__(self, preset: str = "paper"):
        self.preset = preset

    @property
    def default_params(self) -> GoalParams:
        env = make_params(self.preset)
        return goal_params(env, goal_distribution(env, "fixed"))

    def reset(self, key, params: GoalParams):
        """A random layout (drawn from `key` as the striking env draws it) and a goal (from a key
        folded off it, so the layouts are today's whatever the goals)."""
        goal = sample_goal(jax.random.fold_in(key, 1), params.goals)
        return self.reset_at(params, sample_layout(key, params.env), goal)

    def reset_at(self, params: GoalParams, puck_xy, goal):
        """A given layout and goal [y_g, bank] (`check_goal` checks one on the host)."""
        goal = jnp.asarray(goal, jnp.float32)
        chex.assert_shape(goal, (GOAL_SIZE,))
        state = GoalState(env=state_at(params.env, puck_xy), goal=goal)
        return goal_observation(state), state

    def step(self, key, state: GoalState, action, params: GoalParams):
        """One step under grid action `action`. No auto-reset: `strike.step_autoreset` takes
        this env as it takes the striking one."""
        accel = actions.action_grid(params.env)[jnp.asarray(action, jnp.int32)]
        return self.step_accel(key, state, accel, params)

    def step_accel(self, key, state: GoalState, accel, params: GoalParams):
        """One step under a continuous acceleration [2]. info adds to the striking env's:
        achieved_goal, desired_goal, is_success (`skill_success`) and strike_pos (with the
        striking env's strike, crosses and puck_vel_after, what `goal_reward` needs to price
        the strike under another goal)."""
        del key
        accel = jnp.asarray(accel, jnp.float32)
        chex.assert_shape(accel, (2,))
        p = with_goal(params.env, state.goal, params.reward)
        env_state, reward, terminated, truncated, info = transition(state.env, accel, p)
        new_state = GoalState(env=env_state, goal=state.goal)
        # The puck rests until the strike in this task, so it is struck where it lay.
        info = {
            **info,
            "achieved_goal": achieved_goal(info),
            "desired_goal": state.goal,
            "is_success": skill_success(info, state.goal),
            "strike_pos": state.env.puck_pos,
        }
        return goal_observation(new_state), new_state, reward, terminated, truncated, info

    def action_grid(self, params: GoalParams) -> jnp.ndarray:
        return actions.action_grid(params.env)

    def project(self, accel, params: GoalParams) -> jnp.ndarray:
        return actions.project(accel, params.env)

    def observation(self, state: GoalState) -> jnp.ndarray:
        return goal_observation(state)

    def __repr__(self) -> str:
        return f"GoalStrikeEnv(preset={self.preset!r})"

