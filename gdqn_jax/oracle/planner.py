"""The model-based oracle: the best open-loop strike for a layout, searched with the true simulator.

The striking task is deterministic, so from a known layout an open-loop plan (one action per step
from the reset) does as well as any policy, and the best plan's return bounds what a learned
policy can score there. The search runs three stages of rounds, each round drawing `samples`
plans, scoring them together with the fixed candidates (the teacher's own plan; for the
continuous variant also the grid teacher's) and the best plan so far, and keeping the best:

1. profile CEM: per axis, three segments of full braking / coasting / full thrust with their
   lengths, then coasting (bang-coast-bang profiles, the time-optimal controls of a double
   integrator). Levels are categorical, lengths Gaussian (rounded); each restart fixes both axes'
   first levels (9 strata), so mirror-image modes are not averaged. The mallet must often first
   move away from the puck to reach a fast, glancing strike, which per-step sampling hardly finds.
2. step CEM (Rubinstein 1999) over the 25 grid actions of every step (or Gaussian accelerations),
   centred on the best plan so far, e.g. the teacher's: `teacher_mix` of each step's mass on it,
       p_t(a) <- (1 - alpha) p_t(a) + alpha #{elites with a_t = a} / K.
3. polish: a (1 + samples) local search on the best plan: 1 to 3 random edits before its strike
   (replace a step or one axis of it, set one axis over an interval, insert or delete a step,
   which retimes the strike).

The teacher and the best so far are candidates in every round, so the plan found is never worse
than the teacher and the best return never decreases. Every candidate is scored by its whole
episode through `env.step` (`env.rollout.rollout_plan`, over H = max_steps_in_episode steps: the
episode's outcome is fixed at its end, later rewards are masked); steps past `horizon` take the
zero action, which shrinks the search space but never the rollout.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import chex
import jax
import jax.numpy as jnp
from flax import struct

from gdqn_jax.env import actions as actions_lib
from gdqn_jax.env.params import GRID_LEVELS, NUM_ACTIONS, EnvParams
from gdqn_jax.env.rollout import NO_OP, OnState, Rollout, live_actions, rollout, rollout_plan
from gdqn_jax.env.strike import StrikeEnv
from gdqn_jax.teachers import paper, privileged, teacher_for


@dataclasses.dataclass(frozen=True)
class OracleConfig:
    """Static settings of the search (shapes and loop lengths). ValueError on a bad value.

    samples: plans drawn per round (the fixed candidates and the best so far are added to them).
    elites: K, the drawn plans a CEM sampler is refitted to. smoothing: alpha of the refits.
    profile_iterations, iterations, polish: rounds of the three stages (module docstring).
    restarts: independent searches per layout (vmapped; they cycle through the 9 strata of the
        profile stage); the best is kept.
    teacher_mix: the step stage's initial mass on the best plan's action at each step (grid).
    factorized: the step stage's grid sampler is a product of per-axis categoricals (5 + 5
        probabilities per step, not 25: far fewer elites fit it).
    horizon: planned steps (None: the whole episode), rounded up to whole blocks; later steps
        take the zero action.
    continuous: search accelerations in the box |a| <= max_accel instead of grid actions.
    init_std, min_std: the step stage's initial and smallest std (continuous), as fractions of
        max_accel.
    block: each decision is held for `block` steps (the coarse problems of the gap experiment).

    The defaults were tuned on the paper preset's fixed layouts (experiments/study.py oracle-gap):
    about 62M env steps per layout.
    """

    samples: int = 512
    elites: int = 32
    smoothing: float = 0.3
    profile_iterations: int = 30
    iterations: int = 0
    polish: int = 60
    restarts: int = 9
    teacher_mix: float = 0.5
    factorized: bool = True
    horizon: int | None = None
    continuous: bool = False
    init_std: float = 0.5
    min_std: float = 0.02
    block: int = 1

    def __post_init__(self):
        def need(cond, name, what):
            if not cond:
                raise ValueError(f"OracleConfig.{name} = {getattr(self, name)!r}: {what}")

        for name in ("samples", "elites", "restarts", "block"):
            value = getattr(self, name)
            need(isinstance(value, int) and not isinstance(value, bool) and value >= 1, name,
                 "must be an integer >= 1")
        for name in ("iterations", "polish", "profile_iterations"):
            value = getattr(self, name)
            need(isinstance(value, int) and not isinstance(value, bool) and value >= 0, name,
                 "must be an integer >= 0")
        need(self.iterations + self.polish + self.profile_iterations >= 1, "iterations",
             "the search needs at least one round (iterations, polish or profile_iterations)")
        need(self.elites <= self.samples + 2, "elites", "must not exceed samples + 2")
        need(self.horizon is None or (isinstance(self.horizon, int) and self.horizon >= 1),
             "horizon", "must be None or an integer >= 1")
        for name in ("continuous", "factorized"):
            need(isinstance(getattr(self, name), bool), name, "must be a bool")
        for name, lo, hi in (("smoothing", 0.0, 1.0), ("teacher_mix", 0.0, 1.0),
                             ("init_std", 0.0, math.inf), ("min_std", 0.0, math.inf)):
            value = getattr(self, name)
            need(isinstance(value, int | float) and not isinstance(value, bool)
                 and math.isfinite(value) and lo <= value <= hi, name,
                 f"must be a number in [{lo}, {hi}]")
        need(self.smoothing > 0.0, "smoothing", "must be > 0 (0 never moves the distribution)")

    def planned_steps(self, max_steps: int) -> int:
        """The number of free decisions: ceil(min(horizon, H) / block)."""
        horizon = max_steps if self.horizon is None else min(self.horizon, max_steps)
        return -(-horizon // self.block)

    def env_steps_per_layout(self, max_steps: int) -> int:
        """Simulated env steps per layout: every candidate of every round is rolled out for the
        whole episode, and each restart rolls the teacher (both teachers if continuous) out."""
        teachers = 2 if self.continuous else 1
        candidates = self.samples + teachers + 1
        rounds = self.iterations + self.polish + self.profile_iterations
        return max_steps * self.restarts * (rounds * candidates + teachers)


@struct.dataclass
class OraclePlan:
    """The planner's answer for a batch of L layouts (leading axis L)."""

    best_return: jnp.ndarray  # [L] float32
    actions: jnp.ndarray  # [L, H] int32 grid actions, or [L, H, 2] float32 accelerations
    steps: jnp.ndarray  # [L] int32: the episode's length; actions past it do not matter
    goal: jnp.ndarray  # [L] bool
    strike: jnp.ndarray  # [L] bool
    teacher_return: jnp.ndarray  # [L] float32: the teacher's return from the same layout
    history: jnp.ndarray  # [L, iterations] float32: the best return after each iteration


# The planner's names for the one rollout: a plan's outcome and its scoring.
Episode = Rollout
episode = rollout_plan


def teacher_plan(env: StrikeEnv, params: EnvParams, puck_xy, max_steps: int,
                 continuous: bool = False, puck_vel=None, world=None,
                 teacher=None, on_state: bool = False) -> jnp.ndarray:
    """The teacher's closed-loop actions from reset_at, as an open-loop plan of length max_steps
    (the zero action after the episode ends). The env is deterministic, so replaying the plan
    reproduces the teacher's episode. continuous: the unprojected accelerations [H, 2].
    `puck_vel`, `world`: the episode's (a moving puck, a drawn world); `teacher`: a grid
    teacher (state, params) -> action in place of the env's default one, which sees the state
    rebuilt from the observation, or with `on_state` the true state (world included)."""
    if continuous:
        policy = OnState(lambda s: paper.teacher_accel(s.mallet_pos, s.mallet_vel,
                                                        s.puck_pos, params))
    else:
        teacher = teacher_for(env) if teacher is None else teacher
        policy = (lambda s: teacher(s, params)) if on_state else OnState(
            lambda s: teacher(s, params))
    out = rollout(env, params, puck_xy, policy, max_steps, continuous, record=True,
                  puck_vel=puck_vel, world=world, on_state=on_state)
    return live_actions(out, 0.0 if continuous else NO_OP)


# The privileged teacher's goal bonus as a fixed candidate of a moving puck's search.
PRIVILEGED_GOAL_BONUS = 100.0


def _privileged_teacher(state, params):
    """The intercepting teacher told the episode's world (`teachers.privileged`): the oracle
    knows the world, and its plan is a fixed candidate, so the oracle is never below it."""
    return privileged.privileged_action(state, params, PRIVILEGED_GOAL_BONUS)


def _expand(decisions, config: OracleConfig, max_steps: int, fill):
    """[P, ...] decisions -> [H, ...] actions: each held `block` steps, then `fill` (no-op)."""
    actions = jnp.repeat(decisions, config.block, axis=0)[:max_steps]
    pad = max_steps - actions.shape[0]
    if pad:
        tail = jnp.full((pad,) + actions.shape[1:], fill, actions.dtype)
        actions = jnp.concatenate([actions, tail])
    return actions


def _decisions(plan, config: OracleConfig, max_steps: int):
    """The inverse of `_expand` on the planned part: the first action of each block."""
    return plan[: config.planned_steps(max_steps) * config.block : config.block]


def _sample_categorical(key, probs, n: int):
    """n draws from each row of probs [P, A] -> [n, P] int32, by inversion of the CDF: one uniform
    per draw instead of the A Gumbels of `jax.random.categorical` (threefry dominates otherwise)."""
    cdf = jnp.cumsum(probs, axis=-1)
    u = jax.random.uniform(key, (n, probs.shape[0], 1)) * cdf[:, -1:]
    index = jnp.sum(u >= cdf, axis=-1, dtype=jnp.int32)
    return jnp.minimum(index, probs.shape[-1] - 1)


_SEGMENTS = 3  # per-axis segments of a profile; the axis coasts (zero acceleration) after them
# Profile levels: full braking, coasting and full thrust (grid-level indices). Bang-coast-bang
# controls use only these; the later stages add the half levels where they pay.
_PROFILE_LEVELS = (0, GRID_LEVELS // 2, GRID_LEVELS - 1)
STRATA = len(_PROFILE_LEVELS) ** 2  # restarts cycle through the first levels of both axes


def _profile_plan(levels, durations, params: EnvParams, config: OracleConfig, max_steps: int):
    """A per-axis piecewise-constant profile -> an [H] grid plan (or [H, 2] accelerations).

    levels [2, S] grid-level indices and durations [2, S] blocks: axis i holds level levels[i, j]
    for durations[i, j] blocks, segment after segment, then the zero level. Bang-bang and
    bang-coast-bang profiles, the time-optimal controls of a double integrator under box limits,
    are such profiles."""
    ends = jnp.cumsum(durations, axis=-1) * config.block  # [2, S], durations count blocks
    t = jnp.arange(max_steps)
    segment = jnp.sum(t[:, None, None] >= ends[None], axis=-1)  # [H, 2]
    padded = jnp.concatenate([levels, jnp.full((2, 1), GRID_LEVELS // 2, levels.dtype)], -1)
    per_axis = jnp.take_along_axis(padded.T, segment, axis=0)  # [H, 2]
    planned = config.planned_steps(max_steps) * config.block
    if planned < max_steps:
        per_axis = jnp.where(t[:, None] < planned, per_axis, GRID_LEVELS // 2)
    plan = per_axis[:, 0] * GRID_LEVELS + per_axis[:, 1]
    if config.continuous:
        return actions_lib.action_grid(params)[plan]
    return plan


@struct.dataclass
class _Search:
    """The carry of one search: the three samplers' parameters and the best plan so far."""

    level_p: jnp.ndarray  # profile stage: [2, S, len(_PROFILE_LEVELS)] level probabilities
    d_mean: jnp.ndarray  # profile stage: [2, S] duration means (blocks)
    d_std: jnp.ndarray  # profile stage: [2, S] duration stds
    dist: Any  # step stage: probs [P, 25] or per axis [P, 2, 5]; continuous (mean, std) [P, 2]
    best_plan: jnp.ndarray  # [H] or [H, 2]
    best: Rollout  # the best plan's outcome
    teacher_return: jnp.ndarray  # the grid teacher's return (scored with the first round)


@struct.dataclass
class _Draw:
    """What a round drew, kept so the round's sampler can be refitted to its elites."""

    plans: jnp.ndarray  # [n, H] or [n, H, 2]
    choice: jnp.ndarray  # profile stage: [n, 2, S] level choices (zeros otherwise)
    durations: jnp.ndarray  # profile stage: [n, 2, S] unrounded durations (zeros otherwise)
    decisions: jnp.ndarray  # step stage: [n, P] or [n, P, 2] (zeros otherwise)


_PROFILE, _STEP, _POLISH = 0, 1, 2


def _mutate(key, plan, window, config: OracleConfig, max_steps: int, amax):
    """The best plan with 1 to 3 random edits among its first `window` decisions (those before its
    episode ends): replace a decision, replace one axis of it, set one axis to one level over an
    interval, insert a decision (the rest moves a block later) or delete one (a block earlier).
    Insertions and deletions retime the strike, which per-step sampling cannot do without
    changing every later step; interval edits move between bang-coast-bang shapes."""
    decisions = _decisions(plan, config, max_steps)
    p = decisions.shape[0]
    index = jnp.arange(p)
    k_count, k_edits = jax.random.split(key)
    count = jax.random.randint(k_count, (), 1, 4)
    fill = jnp.zeros((2,), jnp.float32) if config.continuous else jnp.int32(NO_OP)

    def edit(d, inputs):
        k, i = inputs
        k_kind, k_pos, k_len, k_value, k_axis = jax.random.split(k, 5)
        kind = jax.random.randint(k_kind, (), 0, 5)
        t = jax.random.randint(k_pos, (), 0, jnp.maximum(window, 1))
        length = jax.random.randint(k_len, (), 1, jnp.maximum(window - t, 1) + 1)
        axis = jax.random.randint(k_axis, (), 0, 2)
        if config.continuous:
            k_u, k_bang = jax.random.split(k_value)
            bang = jax.random.randint(k_bang, (2,), -1, 2).astype(jnp.float32) * amax
            uniform = jax.random.uniform(k_u, (2,), minval=-amax, maxval=amax)
            value = jnp.where(jax.random.bernoulli(k_u), bang, uniform)
            on_axis = jnp.arange(2) == axis
            one_axis = jnp.where(on_axis, value, d[t])
            interval = jnp.where(on_axis[None], value[None], d)
        else:
            value = jax.random.randint(k_value, (), 0, NUM_ACTIONS)
            level = value % GRID_LEVELS
            x_only = level * GRID_LEVELS + d % GRID_LEVELS
            y_only = (d // GRID_LEVELS) * GRID_LEVELS + level
            set_axis = jnp.where(axis == 0, x_only, y_only)  # [p]: every decision, one axis set
            one_axis = set_axis[t]
            interval = set_axis
        in_interval = (index >= t) & (index < t + length)
        replaced = d.at[t].set(value)
        axis_replaced = d.at[t].set(one_axis)
        interval_set = jnp.where(_bcast(in_interval, d), interval, d)
        src = jnp.where(index < t, index, index - 1)
        inserted = jnp.where(_bcast(index == t, d), value, d[jnp.maximum(src, 0)])
        src = index + (index >= t)
        deleted = jnp.where(_bcast(src >= p, d), fill, d[jnp.minimum(src, p - 1)])
        out = jnp.stack([replaced, axis_replaced, interval_set, inserted, deleted])[kind]
        return jnp.where(i < count, out, d), None

    keys = jax.random.split(k_edits, 3)
    decisions, _ = jax.lax.scan(edit, decisions, (keys, jnp.arange(3)))
    return _expand(decisions, config, max_steps, fill)


def _bcast(mask, like):
    return mask.reshape(mask.shape + (1,) * (like.ndim - 1))


def _rounds(config: OracleConfig):
    """The static schedule: (stage, first round of its stage) per round."""
    stages = ([_PROFILE] * config.profile_iterations + [_STEP] * config.iterations
              + [_POLISH] * config.polish)
    first = [i == 0 or stages[i - 1] != s for i, s in enumerate(stages)]
    return jnp.asarray(stages, jnp.int32), jnp.asarray(first)


def _search(key, stratum, env: StrikeEnv, params: EnvParams, puck_xy, config: OracleConfig,
            max_steps: int, puck_vel=None, world=None, seeds=None):
    """One search from one layout: the rounds of the three stages, each drawing `samples` plans,
    scoring them with the fixed candidates (the teachers) and the best so far, and refitting its
    sampler to the top `elites`. One rollout function serves every round (one compile).
    `puck_vel` and `world`: the episode's moving puck and drawn world (the oracle knows them);
    with a moving puck the privileged teacher's plan is a fixed candidate too. `seeds`: None,
    or plans [S, H] (or [S, H, 2]) of better strikes found elsewhere (a policy's recorded
    actions), fixed candidates after the teachers' in every round, so the plan found is never
    worse than any of them; None leaves the default search's program as it is."""
    continuous = config.continuous
    decisions = config.planned_steps(max_steps)
    n = config.samples
    amax = params.max_accel
    fill = 0.0 if continuous else NO_OP
    alpha = config.smoothing
    n_levels = len(_PROFILE_LEVELS)
    episode = dict(puck_vel=puck_vel, world=world)
    evaluate = jax.vmap(lambda plan: rollout_plan(env, params, puck_xy, plan, continuous,
                                                  **episode))

    grid_teacher = teacher_plan(env, params, puck_xy, max_steps, **episode)
    if continuous:
        # The unprojected teacher, and the paper's teacher (projected onto the grid) as a second
        # fixed candidate: the continuous search is never worse than either.
        fixed = jnp.stack([env.action_grid(params)[grid_teacher],
                           teacher_plan(env, params, puck_xy, max_steps, continuous=True,
                                        **episode)])
    elif puck_vel is not None:
        fixed = jnp.stack([grid_teacher, teacher_plan(env, params, puck_xy, max_steps, **episode,
                                                      teacher=_privileged_teacher,
                                                      on_state=True)])
    else:
        fixed = grid_teacher[None]
    if seeds is not None:
        fixed = jnp.concatenate([fixed, jnp.asarray(seeds, fixed.dtype)])

    def seed_distribution(plan):
        """The step stage's sampler centred on a plan (held per block): its mean with std
        init_std (continuous), or `teacher_mix` of each step's mass on its action (grid)."""
        seed = _decisions(plan, config, max_steps)
        if continuous:
            return (seed, jnp.full_like(seed, config.init_std) * amax)
        if config.factorized:
            axes = jnp.stack([seed // GRID_LEVELS, seed % GRID_LEVELS], axis=-1)
            uniform = (1.0 - config.teacher_mix) / GRID_LEVELS
            return config.teacher_mix * jax.nn.one_hot(axes, GRID_LEVELS) + uniform
        uniform = (1.0 - config.teacher_mix) / NUM_ACTIONS
        return config.teacher_mix * jax.nn.one_hot(seed, NUM_ACTIONS) + uniform

    # The stratum fixes both axes' first profile levels, so that the search of each mode (move
    # away along y first, or not) does not average with its mirror image.
    level_p = jnp.full((2, _SEGMENTS, n_levels), 1.0 / n_levels)
    first_levels = jnp.stack([stratum // n_levels, stratum % n_levels]) % n_levels
    level_p = level_p.at[:, 0].set(jax.nn.one_hot(first_levels, n_levels))
    ones = jnp.ones((2, _SEGMENTS), jnp.float32)
    # No plan scored yet: a polish stage that comes first edits the teacher's whole plan.
    dummy = Rollout(ret=-jnp.inf, goal=jnp.bool_(False), strike=jnp.bool_(False),
                    steps=jnp.int32(max_steps))
    init = _Search(level_p=level_p, d_mean=ones * decisions / 8.0, d_std=ones * decisions / 8.0,
                   dist=seed_distribution(grid_teacher if not continuous else fixed[1]),
                   best_plan=fixed[0], best=dummy, teacher_return=jnp.float32(0.0))
    dec_shape = (n, decisions) + ((2,) if continuous else ())
    dec_dtype = jnp.float32 if continuous else jnp.int32

    def draw_profile(search: _Search, key, first):
        del first
        k_levels, k_durations = jax.random.split(key)
        choice = _sample_categorical(k_levels, search.level_p.reshape(-1, n_levels), n)
        choice = choice.reshape(n, 2, _SEGMENTS)
        raw = search.d_mean + search.d_std * jax.random.normal(k_durations, (n, 2, _SEGMENTS))
        raw = jnp.clip(raw, 0.0, decisions)
        levels = jnp.asarray(_PROFILE_LEVELS, jnp.int32)[choice]
        blocks = jnp.round(raw).astype(jnp.int32)
        plans = jax.vmap(lambda a, b: _profile_plan(a, b, params, config, max_steps))(
            levels, blocks)
        return search, _Draw(plans=plans, choice=choice, durations=raw,
                             decisions=jnp.zeros(dec_shape, dec_dtype))

    def draw_step(search: _Search, key, first):
        # Entering the stage, centre the sampler on the best plan so far (the teacher's, or
        # better: the teacher is a candidate from the first round on).
        fresh = seed_distribution(search.best_plan)
        dist = jax.tree.map(lambda a, b: jnp.where(first, a, b), fresh, search.dist)
        if continuous:
            mean, std = dist
            drawn = jnp.clip(mean + std * jax.random.normal(key, dec_shape), -amax, amax)
        elif config.factorized:
            axes = _sample_categorical(key, dist.reshape(-1, GRID_LEVELS), n)
            axes = axes.reshape(n, decisions, 2)
            drawn = axes[..., 0] * GRID_LEVELS + axes[..., 1]
        else:
            drawn = _sample_categorical(key, dist, n)
        plans = jax.vmap(lambda d: _expand(d, config, max_steps, fill))(drawn)
        zeros = jnp.zeros((n, 2, _SEGMENTS))
        return search.replace(dist=dist), _Draw(plans=plans, choice=zeros.astype(jnp.int32),
                                                durations=zeros, decisions=drawn)

    def draw_polish(search: _Search, key, first):
        del first
        # Edit only the decisions before the best plan's episode ends (and the one at its end).
        window = jnp.minimum(search.best.steps // config.block + 1, decisions)
        plans = jax.vmap(
            lambda k: _mutate(k, search.best_plan, window, config, max_steps, amax)
        )(jax.random.split(key, n))
        zeros = jnp.zeros((n, 2, _SEGMENTS))
        return search, _Draw(plans=plans, choice=zeros.astype(jnp.int32), durations=zeros,
                             decisions=jnp.zeros(dec_shape, dec_dtype))

    def refit_profile(search: _Search, draw: _Draw, top):
        level_p = (1 - alpha) * search.level_p + alpha * jax.nn.one_hot(
            draw.choice[top], n_levels).mean(0)
        d_mean = (1 - alpha) * search.d_mean + alpha * draw.durations[top].mean(0)
        d_std = (1 - alpha) * search.d_std + alpha * draw.durations[top].std(0)
        return search.replace(level_p=level_p, d_mean=d_mean, d_std=jnp.maximum(d_std, 0.5))

    def refit_step(search: _Search, draw: _Draw, top):
        elites = draw.decisions[top]
        if continuous:
            mean, std = search.dist
            mean = (1 - alpha) * mean + alpha * elites.mean(0)
            std = (1 - alpha) * std + alpha * elites.std(0)
            return search.replace(dist=(mean, jnp.maximum(std, config.min_std * amax)))
        if config.factorized:
            axes = jnp.stack([elites // GRID_LEVELS, elites % GRID_LEVELS], axis=-1)
            freq = jax.nn.one_hot(axes, GRID_LEVELS).mean(0)
        else:
            freq = jax.nn.one_hot(elites, NUM_ACTIONS).mean(0)
        return search.replace(dist=(1 - alpha) * search.dist + alpha * freq)

    def refit_none(search: _Search, draw: _Draw, top):
        del draw, top
        return search

    def round_(search: _Search, inputs):
        stage, first, key = inputs
        search, draw = jax.lax.switch(stage, [draw_profile, draw_step, draw_polish],
                                      search, key, first)
        candidates = jnp.concatenate([draw.plans, fixed, search.best_plan[None]])
        outcome = evaluate(candidates)
        # The best so far is a candidate, so the best return never decreases; ties keep the
        # earliest candidate (lax.top_k is stable).
        _, top_all = jax.lax.top_k(outcome.ret, 1)
        best_i = top_all[0]
        # Refit to the elites among the drawn plans only (fixed plans have no sampler values).
        _, top = jax.lax.top_k(outcome.ret[:n], min(config.elites, n))
        search = jax.lax.switch(stage, [refit_profile, refit_step, refit_none], search, draw, top)
        search = search.replace(
            best_plan=candidates[best_i],
            best=jax.tree.map(lambda a: a[best_i], outcome),
            teacher_return=outcome.ret[n],  # the grid teacher is the first fixed candidate
        )
        return search, search.best.ret

    stages, first = _rounds(config)
    keys = jax.random.split(key, stages.shape[0])
    final, history = jax.lax.scan(round_, init, (stages, first, keys))
    return final, history


def _plan_one(key, params: EnvParams, puck_xy, env: StrikeEnv, config: OracleConfig,
              max_steps: int, puck_vel=None, world=None, seeds=None) -> OraclePlan:
    chex.assert_shape(puck_xy, (2,))
    keys = jax.random.split(key, config.restarts)
    finals, histories = jax.vmap(
        lambda k, stratum: _search(k, stratum, env, params, puck_xy, config, max_steps,
                                   puck_vel, world, seeds)
    )(keys, jnp.arange(config.restarts) % STRATA)
    best = jnp.argmax(finals.best.ret)
    return OraclePlan(
        best_return=finals.best.ret[best],
        actions=finals.best_plan[best],
        steps=finals.best.steps[best],
        goal=finals.best.goal[best],
        strike=finals.best.strike[best],
        teacher_return=finals.teacher_return[best],
        history=histories.max(0),
    )


class Planner:
    """`plan(key, params, puck_xy [L, 2]) -> OraclePlan`: the search for a batch of layouts, each
    batch size compiled once (ahead of time) and reused by every later call."""

    def __init__(self, env: StrikeEnv, config: OracleConfig, max_steps: int):
        self.config = config
        self.max_steps = max_steps

        def one(key, params, puck_xy, puck_vel=None, world=None):
            return _plan_one(key, params, puck_xy, env, config, max_steps, puck_vel, world)

        self._jitted = {
            False: jax.jit(jax.vmap(one, in_axes=(None, None, 0))),
            True: jax.jit(jax.vmap(one, in_axes=(0, None, 0))),
            # episodes: a moving puck and a drawn world per layout (always per-layout keys)
            "episodes": jax.jit(jax.vmap(one, in_axes=(0, None, 0, 0, 0))),
            # seeded: one key for all, fixed candidate plans [S, H] per layout
            "seeded": jax.jit(jax.vmap(
                lambda key, params, puck_xy, seeds: _plan_one(key, params, puck_xy, env, config,
                                                              max_steps, seeds=seeds),
                in_axes=(None, None, 0, 0))),
        }
        self._compiled: dict = {}

    def compiled(self, key, params: EnvParams, batch: int, per_layout_keys: bool = False):
        """The executable for `batch` layouts (compiled on first use; time it from outside)."""
        tag = (batch, per_layout_keys, key.shape, str(key.dtype), jax.tree.structure(params),
               tuple((a.shape, a.dtype) for a in jax.tree.leaves(params)))
        if tag not in self._compiled:
            xy = jax.ShapeDtypeStruct((batch, 2), jnp.float32)
            self._compiled[tag] = self._jitted[per_layout_keys].lower(key, params, xy).compile()
        return self._compiled[tag]

    def plan_episodes(self, keys, params: EnvParams, puck_xy, puck_vel, world) -> OraclePlan:
        """The search for a batch of episodes of the task family: layouts [L, 2], the puck's
        initial velocities [L, 2] and their worlds (an `env.state.World` with leading axis L),
        one key per episode [L]. The oracle knows each episode's world."""
        puck_xy = jnp.asarray(puck_xy, jnp.float32)
        puck_vel = jnp.asarray(puck_vel, jnp.float32)
        chex.assert_shape(puck_vel, puck_xy.shape)
        chex.assert_shape(keys, (puck_xy.shape[0],))
        if int(params.max_steps_in_episode) != self.max_steps:
            raise ValueError(
                f"params.max_steps_in_episode = {int(params.max_steps_in_episode)}: the planner "
                f"was built for {self.max_steps}; make a new one"
            )
        params = jax.tree.map(jnp.asarray, params)
        return self._jitted["episodes"](keys, params, puck_xy, puck_vel, world)

    def plan_seeded(self, key, params: EnvParams, puck_xy, seeds) -> OraclePlan:
        """The search for layouts [L, 2] with fixed candidate plans `seeds` [L, S, H] (grid
        actions; `_search`), one key for all: a re-search of layouts where a better strike than
        the default search's is known (`results.reseed`)."""
        puck_xy = jnp.asarray(puck_xy, jnp.float32)
        seeds = jnp.asarray(seeds)
        chex.assert_rank(seeds, 4 if self.config.continuous else 3)
        chex.assert_axis_dimension(seeds, 0, puck_xy.shape[0])
        chex.assert_axis_dimension(seeds, 2, self.max_steps)
        if int(params.max_steps_in_episode) != self.max_steps:
            raise ValueError(
                f"params.max_steps_in_episode = {int(params.max_steps_in_episode)}: the planner "
                f"was built for {self.max_steps}; make a new one"
            )
        params = jax.tree.map(jnp.asarray, params)
        return self._jitted["seeded"](key, params, puck_xy, seeds)

    def __call__(self, key, params: EnvParams, puck_xy) -> OraclePlan:
        puck_xy = jnp.asarray(puck_xy, jnp.float32)
        chex.assert_rank(puck_xy, 2)
        chex.assert_axis_dimension(puck_xy, 1, 2)
        if int(params.max_steps_in_episode) != self.max_steps:
            raise ValueError(
                f"params.max_steps_in_episode = {int(params.max_steps_in_episode)}: the planner "
                f"was built for {self.max_steps}; make a new one"
            )
        per_layout = key.ndim > 0
        if per_layout:
            chex.assert_shape(key, (puck_xy.shape[0],))
        params = jax.tree.map(jnp.asarray, params)
        return self.compiled(key, params, puck_xy.shape[0], per_layout)(key, params, puck_xy)


_PLANNERS: dict = {}


def make_planner(env: StrikeEnv, params: EnvParams, config: OracleConfig | None = None) -> Planner:
    """The planner for `config`, for batches of layouts puck_xy [L, 2].

    `params` fixes the episode length H (static, read on the host); the params passed to a call
    are traced and may differ in every other field. `key` is one key, shared by every layout (so
    a layout's plan does not depend on the batch it is in), or one key per layout [L]. The
    teacher's return in the result is always the grid teacher's (the paper's P_A{pi(s)}).
    Planners are cached per (env type and preset, config, H), so their compilations are shared."""
    config = OracleConfig() if config is None else config
    max_steps = int(params.max_steps_in_episode)
    if type(env) is StrikeEnv:  # stateless but for its preset name: safe to share
        tag = (env.preset, config, max_steps)
        if tag not in _PLANNERS:
            _PLANNERS[tag] = Planner(env, config, max_steps)
        return _PLANNERS[tag]
    return Planner(env, config, max_steps)
