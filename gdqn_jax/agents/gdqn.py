"""Guided DQN (the paper's Algorithm 1) and its ablations down to plain double DQN.

The whole loop (acting, env stepping with auto-reset, storing, sampling, the update and the
target schedule) is one `lax.scan` per chunk. Everything in `HParams` is traced, so seeds and
hyper-parameters vmap in one program; the static `TrainConfig` picks the program. One env step,
then one gradient step, as in Algorithm 1.

Acting (Algorithm 1, lines 9-13): in a guided episode (probability eps_p, drawn at each episode
start) a_t = P_A{pi(s_t)}; otherwise with probability epsilon a uniform action, else
a_t = P_A{A[argmax_a Q(s_t, a)] + n_t} with n_t an Ornstein-Uhlenbeck process reset each episode.

Update: y = r + gamma (1 - terminated) Q_target(s', argmax_a Q(s', a)) (double DQN); a truncated
step bootstraps. Every C updates theta^- <- theta and C <- C * C_r (Section 4.6).

The trainer is a ladder of top-level pure functions, each taking the static `Components` first:
`table_step` (act, step one table, start its next episode), `step_tables` (one table, or N under
one vmap, and the store), `sample_batch` / `loss_fn` / `sgd_step` (one gradient step),
`learn` (updates per step and the target schedule), `train_step` and `run_chunk`.
`make_train` binds them to the run's components.

Beyond the paper (each off by default, so the defaults are Algorithm 1 exactly):
- `num_envs` tables, stepped by one vmapped env call per scan step, each with its own key,
  guided flag, OU state and episode return; `updates_per_step` gradient steps per scan step.
  At num_envs = 1 the tables have no leading axis and the program is the one-table one.
- `n_step` > 1: n-step double-DQN targets over windows of one table's consecutive transitions,
  cut exactly at a terminal (no bootstrap) or a truncation (bootstrap from the true final obs).
- `teacher`: the guide of the guided episodes (`Guide`): the paper's (Section 4.5), the aimed
  one, or the shipped oracle plans replayed on the fixed layouts.
- `features`: the Q-network's input, the raw observation or it with geometric (or aim, or aim
  and the aimed teacher's advised action) features computed from it
  (`gdqn_jax.agents.features`); the buffer then stores the features. The aim these features
  and the aimed teacher use depends on the puck at rest alone: each table searches it at its
  episode's reset and carries it (`Table.aim`).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from functools import partial
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from gdqn_jax.agents import exploration, learned_aim, losses, replay, schedules, skills
from gdqn_jax.agents.common import (  # noqa: F401  (re-exported: their home was this module)
    IMITATION,
    TEACHERS,
    ChunkMetrics,
    TrainConfig,
    Trainer,
    summarize_chunk,
    tree_select,
    whole_run,
)
from gdqn_jax.agents.features import make_features, obs_scale
from gdqn_jax.agents.hyper import build_hparams, checker
from gdqn_jax.agents.networks import QNetwork
from gdqn_jax.env import EnvParams, StrikeEnv, step_autoreset
from gdqn_jax.env import goals as goals_lib
from gdqn_jax.env.goals import GoalParams
from gdqn_jax.env.params import FIXED_NAMES, NUM_ACTIONS
from gdqn_jax.env.rollout import NO_OP
from gdqn_jax.teachers import aimed, teacher_for


@struct.dataclass
class HParams:
    """Traced hyper-parameters: a sweep is a vmap over a batch of these, not a recompile."""

    learning_rate: jax.Array  # RMSProp's step size
    discount: jax.Array  # gamma of the TD targets
    epsilon_start: jax.Array  # the chance of a uniform action at the start
    epsilon_end: jax.Array  # and after the ramp
    epsilon_warmup: jax.Array  # env steps of the linear ramp start -> end (0: constant end)
    eps_p: jax.Array  # probability that an episode is played by the teacher
    ou_theta: jax.Array  # the OU noise's rate of return to 0
    ou_sigma: jax.Array  # 0 switches the local exploration off
    ou_dt: jax.Array  # the OU noise's time step
    ou_repel: jax.Array  # 1: the authors' mean-repelling update x += theta (x - mu) dt
    # With num_envs > 1, table k explores with epsilon and OU sigma scaled by
    # exp(-explore_spread k / (N - 1)) (Ape-X style: some tables near greedy, some wide); 0: all
    # tables alike.
    explore_spread: jax.Array
    demo_weight: jax.Array  # lambda of the imitation loss (with guidance.imitation)
    demo_margin: jax.Array  # its margin, in return units
    # > 0: demo_weight fades linearly to 0 at this many env steps (0: constant)
    demo_fade_steps: jax.Array
    # > 0: distillation first (DAgger): below this many env steps the loss is the imitation
    # loss alone, on the teacher's labels of the learner's own states; the TD loss joins after
    distill_steps: jax.Array
    # The jump start (TrainConfig.jump_start): the teacher's first horizon, in steps, how much
    # each shortening takes off, and the score's tolerance (a fraction of the reference).
    jump_horizon: jax.Array
    jump_step: jax.Array  # the jump start's shortening, in steps
    jump_tolerance: jax.Array  # its score's tolerance
    target_first: jax.Array  # the first target period C_0 (in target_unit)
    target_growth: jax.Array  # C_r; 1 gives the fixed period of DQN
    target_grow_every: jax.Array  # grow C only at every k-th copy (the authors' code: 2)
    rms_decay: jax.Array  # RMSProp's decay of the squared gradients
    rms_eps: jax.Array  # RMSProp's epsilon
    # The learning rate's factor at the end of the run (loop.total_steps), reached linearly in
    # env steps from 1 at the start; 1 keeps it constant (the paper). Settles a policy that the
    # updates keep turning over, as supervised training does with a decaying rate.
    lr_end: jax.Array


# Defaults. discount 0.99 rather than the authors' 0.999: with 150-step episodes and a strike
# worth ~500 against a time penalty of 0.5 a step, 0.99 keeps Q-targets within a few hundred and
# learned markedly faster in our runs, while still valuing a strike 50 steps away at 0.6 of its
# worth, so striking early still pays (docs/learning-study.md records the comparison).
HPARAM_DEFAULTS: dict[str, dict[str, float]] = {
    "gdqn": dict(
        learning_rate=2.5e-4, discount=0.99, epsilon_start=1.0, epsilon_end=0.1,
        epsilon_warmup=10_000, eps_p=0.1, ou_theta=0.5, ou_sigma=5.0, ou_dt=0.05,
        ou_repel=0.0, explore_spread=0.0, demo_weight=1.0, demo_margin=10.0, demo_fade_steps=0,
        distill_steps=0, jump_horizon=60, jump_step=5, jump_tolerance=0.05, target_first=200,
        target_growth=1.2, target_grow_every=1, rms_decay=0.999, rms_eps=1e-6, lr_end=1.0,
    ),
}
# Plain double DQN: no teacher, no OU noise, a fixed period (the paper's DDQN_1000).
HPARAM_DEFAULTS["ddqn"] = {
    **HPARAM_DEFAULTS["gdqn"], "eps_p": 0.0, "ou_sigma": 0.0, "target_first": 1000,
    "target_growth": 1.0,
}
HPARAM_NAMES = tuple(f.name for f in dataclasses.fields(HParams))


def make_hparams(algo: str = "gdqn", **overrides: Any) -> HParams:
    """Defaults for `algo` with overrides, validated on the host (ValueError naming the field)."""
    hp = build_hparams(HParams, HPARAM_DEFAULTS, HPARAM_NAMES, algo, overrides)
    return validate_hparams(hp)


def validate_hparams(hp: HParams) -> HParams:
    need = checker(hp)

    need("learning_rate", lambda v: v > 0, "must be positive")
    need("discount", lambda v: (v >= 0) & (v <= 1), "must lie in [0, 1]")
    for name in ("epsilon_start", "epsilon_end", "eps_p"):
        need(name, lambda v: (v >= 0) & (v <= 1), "a probability must lie in [0, 1]")
    need("epsilon_warmup", lambda v: v >= 0, "must be non-negative")
    need("ou_theta", lambda v: v > 0, "must be positive")
    need("ou_sigma", lambda v: v >= 0, "must be non-negative")
    need("ou_dt", lambda v: v > 0, "must be positive")
    need("ou_repel", lambda v: (v == 0) | (v == 1), "must be 0 (mean-reverting) or 1")
    need("explore_spread", lambda v: v >= 0, "must be non-negative")
    need("demo_weight", lambda v: v >= 0, "must be non-negative")
    need("demo_margin", lambda v: v >= 0, "must be non-negative")
    need("demo_fade_steps", lambda v: v >= 0, "must be non-negative (0: no fading)")
    need("distill_steps", lambda v: v >= 0, "must be non-negative (0: no distillation phase)")
    need("jump_horizon", lambda v: v >= 0, "a horizon in steps must be non-negative")
    need("jump_step", lambda v: v >= 1, "must be at least 1 step")
    need("jump_tolerance", lambda v: (v >= 0) & (v <= 1), "a fraction must lie in [0, 1]")
    need("target_first", lambda v: v >= 1, "must be at least 1")
    need("target_growth", lambda v: v >= 1, "C_r must be >= 1")
    need("target_grow_every", lambda v: (v >= 1) & (v == np.round(v)), "a positive integer")
    need("rms_decay", lambda v: (v > 0) & (v < 1), "must lie in (0, 1)")
    need("rms_eps", lambda v: v > 0, "must be positive")
    need("lr_end", lambda v: (v >= 0) & (v <= 1), "a fraction of the rate must lie in [0, 1]")
    return hp


@struct.dataclass
class Learner:
    """What the gradient steps change: the online and target networks, the optimiser and the
    target schedule, and the number of updates made."""

    params: Any
    target_params: Any
    opt_state: Any
    target: schedules.TargetSchedule
    updates: jax.Array  # int32


@struct.dataclass
class Table:
    """What each table carries between steps (a leading [num_envs] axis when num_envs > 1)."""

    env_state: Any
    obs: jax.Array
    ou: exploration.OUState
    guided: jax.Array  # bool: the current episode is played by the teacher
    episode_return: jax.Array
    plan: Any = None  # int32: the fixed layout of an oracle-guided episode, else None
    # The aimed teacher's (and aim features') contact-normal angle for the table's puck,
    # searched once per episode at its reset (float32); None where neither uses it.
    aim: Any = None


@struct.dataclass
class JumpStart:
    """The jump-start curriculum (Uchendu et al. 2023): the teacher plays the first `horizon`
    steps of each learner episode, and the horizon shortens by `jump_step` whenever the
    learner's episodes of a chunk score within `jump_tolerance` of the `reference`, the score
    that earned the last shortening (the first chunk's score to begin with)."""

    horizon: jax.Array  # int32 steps
    reference: jax.Array  # float32; NaN until the first chunk with a learner episode
    total: jax.Array  # float32: the returns of this chunk's learner episodes, summed
    count: jax.Array  # int32: their number


@struct.dataclass
class TrainState:
    learner: Learner
    tables: Table
    buffer: replay.BufferState
    key: jax.Array  # one key, or with num_envs > 1 one per table [num_envs]
    env_steps: jax.Array  # int32, env steps of every table
    episodes: jax.Array  # int32, finished episodes
    jump: Any = None  # JumpStart with config.guidance.jump_start, else None

    # Read-only views by the flat names the runner, the tests and users' code read.
    params = property(lambda self: self.learner.params)
    target_params = property(lambda self: self.learner.target_params)
    opt_state = property(lambda self: self.learner.opt_state)
    target = property(lambda self: self.learner.target)
    updates = property(lambda self: self.learner.updates)
    env_state = property(lambda self: self.tables.env_state)
    obs = property(lambda self: self.tables.obs)
    ou = property(lambda self: self.tables.ou)
    guided = property(lambda self: self.tables.guided)
    episode_return = property(lambda self: self.tables.episode_return)
    plan = property(lambda self: self.tables.plan)
    aim = property(lambda self: self.tables.aim)


def make_q_network(config: TrainConfig, env_params: EnvParams):
    """(net, q_values(params, obs[..., 8])). `net.init` takes the raw observation, or with
    features on an input of `features.feature_size(config.network.features)`. A goal run's network
    (GoalParams) takes the goal env's observation [..., 10] (`skills.make_goal_q_network`)."""
    if isinstance(env_params, GoalParams):
        return skills.make_goal_q_network(config, env_params)
    net = QNetwork(hidden=tuple(config.network.hidden), num_actions=NUM_ACTIONS,
                   layer_norm=bool(config.network.layer_norm))
    if config.network.features == "raw":  # the paper's input, scaled inside the network (as always)
        scale = obs_scale(env_params)

        def q_values(params, obs):
            return net.apply(params, obs, scale)
    elif config.network.features == "learned_aim":  # the aim network inside, on the raw observation
        net = learned_aim.AimedQNetwork(
            features=make_features("learned_aim", env_params), env_params=env_params,
            hidden=tuple(config.network.hidden), num_actions=NUM_ACTIONS,
            layer_norm=bool(config.network.layer_norm), refine=bool(config.guidance.aim_refine),
            aim_hidden=(int(config.network.aim_width),) * len(learned_aim.AIM_HIDDEN),
            aim_symmetric=bool(config.network.aim_symmetric))
        q_values = net.apply
    else:
        features = make_features(config.network.features, env_params,
                                 config.guidance.aim_goal_bonus,
                                 config.guidance.aim_search, config.guidance.aim_margin)

        def q_values(params, obs):
            return net.apply(params, features(obs))

    return net, q_values


def make_optimizer():
    # RMSProp as the paper; the learning rate, decay and eps sit in the state so they vmap.
    return optax.inject_hyperparams(optax.rmsprop)(learning_rate=1e-3, decay=0.999, eps=1e-6)


class Guide(NamedTuple):
    """The teacher of the guided episodes.

    `action(env_state, plan, aim)`: its grid action (`aim` is the episode's carried aim, or None
    to search it). `start(key, obs, env_state, guided)`: the episode start it asks for, as
    (obs, env_state, plan); only the oracle's moves a guided episode onto one of its layouts."""

    action: Callable
    start: Callable


def _start_anywhere(key, obs, env_state, guided):
    return obs, env_state, None


def make_guide(config: TrainConfig, env: StrikeEnv, env_params: EnvParams,
               oracle_plans=None) -> Guide:
    """"paper": the Section 4.5 teacher (head for the puck at top speed). "aimed": the aimed
    teacher of `gdqn_jax.teachers.aimed` (comes round onto the puck-goal line at full diagonal
    speed). "oracle": the shipped oracle plans of the preset's fixed layouts, replayed open
    loop; a guided episode then starts on one of those layouts (`plan` is its index). The plans
    are passed in (`oracle_plans`: {fixed layout: {"actions", "puck_xy"}}, as
    `oracle.shipped_oracle_plans(preset)` reads them; `registry.make_train` passes them)."""
    if config.guidance.teacher == "paper":
        teacher = teacher_for(env)
        return Guide(lambda state, plan, aim=None: teacher(state, env_params),
                     _start_anywhere)
    if config.guidance.teacher == "aimed":
        bonus, search = float(config.guidance.aim_goal_bonus), config.guidance.aim_search
        margin = float(config.guidance.aim_margin)
        return Guide(lambda state, plan, aim=None: aimed.aimed_teacher_action(
            state, env_params, bonus, aim, search, margin), _start_anywhere)
    if oracle_plans is None:
        raise ValueError("teacher='oracle': the guide needs the oracle's plans (oracle_plans="
                         "gdqn_jax.oracle.shipped_oracle_plans(preset))")
    table = oracle_plans
    horizon = int(env_params.max_steps_in_episode)
    actions = np.full((len(FIXED_NAMES), horizon), NO_OP, np.int32)
    for i, name in enumerate(FIXED_NAMES):
        plan = table[name]["actions"][:horizon]
        actions[i, :len(plan)] = plan
    actions = jnp.asarray(actions)
    xy = jnp.asarray([table[n]["puck_xy"] for n in FIXED_NAMES], jnp.float32)

    def action(state, plan, aim=None):
        t = jnp.minimum(state.time, horizon - 1)
        return actions[jnp.maximum(plan, 0), t]

    def start(key, obs, env_state, guided):
        plan = jax.random.randint(jax.random.fold_in(key, 1), (), 0, xy.shape[0])
        g_obs, g_state = env.reset_at(env_params, xy[plan])
        env_state = tree_select(guided, g_state, env_state)
        return jnp.where(guided, g_obs, obs), env_state, jnp.where(guided, plan, -1)

    return Guide(action, start)


class Components(NamedTuple):
    """The static pieces of a training run, built once by `make_components`."""

    config: TrainConfig
    env: StrikeEnv
    env_params: EnvParams
    net: QNetwork
    q_values: Callable  # (params, raw obs) -> Q
    # The network sees `store(obs, aim)`, which is also what the buffer stores: the features,
    # computed once as the step is taken (an aim search per observation is too much to redo
    # for every minibatch). `q_stored(params, stored)` is the network on a stored row.
    store: Callable
    q_stored: Callable
    # (env_state, params) -> the episode's aim (params: the learner's, for the learned aim that
    # `aim_refine`'s teacher flies); None where unused
    search_aim: Callable | None
    buffer: replay.Replay
    optimizer: optax.GradientTransformation
    grid: jax.Array  # the 5x5 action grid's accelerations
    guide: Guide
    # features="advice" with the aimed teacher: the features hold the guide's own action (the
    # observation holds the state exactly), so acting reads it instead of searching again.
    advice_is_guide: bool


def make_components(config: TrainConfig, env: StrikeEnv, env_params: EnvParams,
                    oracle_plans=None) -> Components:
    config = config.validate()
    net, q_values = make_q_network(config, env_params)
    if isinstance(env_params, GoalParams):  # the goal-conditioned task (agents/skills.py)
        return Components(
            config=config, env=env, env_params=env_params, net=net, q_values=q_values,
            store=lambda obs, aim: obs, q_stored=q_values,
            search_aim=_ignore_params(skills.search_aim(config, env_params))
            if config.guidance.teacher == "aimed" else None,
            buffer=replay.make_replay(config.replay.buffer_size, config.replay.batch_size),
            optimizer=make_optimizer(), grid=env.action_grid(env_params),
            guide=Guide(skills.guide_action(config, env, env_params), _start_anywhere),
            advice_is_guide=False)
    if config.network.features in ("raw", "learned_aim"):  # the buffer holds the raw observation
        store, q_stored = (lambda obs, aim: obs), q_values
    else:
        features = make_features(config.network.features, env_params,
                                 config.guidance.aim_goal_bonus,
                                 config.guidance.aim_search, config.guidance.aim_margin)
        if config.network.features in ("aim", "advice"):
            store = features
        else:
            store = lambda obs, aim: features(obs)
        q_stored = net.apply
    search_aim = None
    if config.guidance.aim_refine:  # the teacher flies the fitted aim network's (refined) aim
        def search_aim(env_state, params):
            return learned_aim.fitted_aim(params["params"]["aim"], env_state.puck_pos,
                                          env_params, params["params"]["aim_offset"],
                                          bool(config.network.aim_symmetric))
    elif config.network.features in ("aim", "advice") or config.guidance.teacher == "aimed":
        def search_aim(env_state, params):
            return aimed.aim(env_state.puck_pos, env_params, config.guidance.aim_goal_bonus,
                             config.guidance.aim_search, float(config.guidance.aim_margin))
    return Components(
        config=config, env=env, env_params=env_params, net=net, q_values=q_values, store=store,
        q_stored=q_stored, search_aim=search_aim,
        buffer=replay.make_replay(config.replay.buffer_size, config.replay.batch_size),
        optimizer=make_optimizer(), grid=env.action_grid(env_params),
        guide=make_guide(config, env, env_params, oracle_plans),
        advice_is_guide=config.network.features == "advice" and config.guidance.teacher == "aimed",
    )


def _ignore_params(search_aim: Callable) -> Callable:
    return lambda env_state, params: search_aim(env_state)


def jump_init(hp: HParams) -> JumpStart:
    return JumpStart(horizon=jnp.round(hp.jump_horizon).astype(jnp.int32),
                     reference=jnp.float32(jnp.nan), total=jnp.float32(0), count=jnp.int32(0))


def jump_update(js: JumpStart, step, tolerance) -> JumpStart:
    """The curriculum's rule at a chunk's end: shorten the horizon by `step` (not below 0) when
    this chunk's learner episodes score at least reference - tolerance |reference|; the score
    that shortens it (or the first score) becomes the reference. A chunk with no learner episode
    changes nothing. The sums start again at 0."""
    has = js.count > 0
    score = js.total / jnp.maximum(js.count, 1).astype(jnp.float32)
    first = jnp.isnan(js.reference)
    promote = has & ~first & (score >= js.reference - tolerance * jnp.abs(js.reference))
    step = jnp.round(step).astype(jnp.int32)
    return JumpStart(horizon=jnp.where(promote, jnp.maximum(js.horizon - step, 0), js.horizon),
                     reference=jnp.where(has & (first | promote), score, js.reference),
                     total=jnp.float32(0), count=jnp.int32(0))


def set_opt_hparams(opt_state, hp: HParams):
    """Write the traced RMSProp settings into the inject_hyperparams state."""
    hyper = dict(opt_state.hyperparams)
    hyper["learning_rate"] = jnp.asarray(hp.learning_rate, jnp.float32)
    hyper["decay"] = jnp.asarray(hp.rms_decay, jnp.float32)
    hyper["eps"] = jnp.asarray(hp.rms_eps, jnp.float32)
    return opt_state._replace(hyperparams=hyper)


def transition(c: Components, obs, action, reward, next_obs, terminated, done=None,
               guided=None, teacher=None, her=None) -> replay.Transition:
    """The stored transition, with the optional leaves the config asks for and None (no leaf,
    no buffer column) elsewhere: `done` for n-step windows, `guided` for imitation of the
    teacher's own steps, `teacher` (its action) for imitation on every step."""
    cfg = c.config
    return replay.Transition(
        obs=obs, action=action, reward=reward, next_obs=next_obs, terminated=terminated,
        done=done if cfg.replay.n_step > 1 else None,
        guided=guided if cfg.guidance.imitation != "off" else None,
        teacher=teacher if cfg.guidance.imitation == "every" else None,
        her=her if cfg.task.her_prob > 0 else None,
    )


def init_table(c: Components, env_key, guide_key, hp: HParams, params) -> Table:
    obs, env_state = c.env.reset(env_key, c.env_params)
    guided = jax.random.bernoulli(guide_key, hp.eps_p)
    obs, env_state, plan = c.guide.start(guide_key, obs, env_state, guided)
    aim = None if c.search_aim is None else c.search_aim(env_state, params)
    return Table(env_state, obs, exploration.ou_init(2), guided, jnp.float32(0), plan, aim)


def init(c: Components, key, hp: HParams) -> TrainState:
    num_envs = c.config.loop.num_envs
    key, net_key, env_key = jax.random.split(key, 3)
    params = c.net.init(net_key, c.store(jnp.zeros(c.env.obs_size, jnp.float32),
                                         jnp.float32(0)))
    net, guide = c.config.network, c.config.guidance
    if net.features == "learned_aim":  # the aim network is fitted first, then frozen
        fit_key = jax.random.fold_in(net_key, 1)
        if isinstance(c.env_params, GoalParams):
            aim = skills.fit_goal_aim(fit_key, params["params"]["aim"], c.env_params.env,
                                      guide.aim_goal_bonus, bool(net.aim_symmetric))
        else:
            aim = learned_aim.fit_aim(fit_key, params["params"]["aim"], c.env_params,
                                      guide.aim_goal_bonus, guide.aim_search, guide.aim_margin,
                                      int(net.aim_fit_pucks), int(net.aim_fit_steps),
                                      bool(net.aim_symmetric))
        params = {**params, "params": {**params["params"], "aim": aim}}
        if guide.aim_refine:  # then the offset that the aim's flown returns ask for
            offset = learned_aim.fit_offset(jax.random.fold_in(net_key, 2),
                                            params["params"]["aim_offset"], aim, c.env_params,
                                            guide.aim_goal_bonus, bool(net.aim_symmetric))
            params = {**params, "params": {**params["params"], "aim_offset": offset}}
    opt_state = set_opt_hparams(c.optimizer.init(params), hp)
    key, guide_key = jax.random.split(key)
    if num_envs == 1:
        tab = init_table(c, env_key, guide_key, hp, params)
    else:
        env_keys = jax.random.split(env_key, num_envs)
        guide_keys = jax.random.split(guide_key, num_envs)
        tab = jax.vmap(partial(init_table, c), in_axes=(0, 0, None, None))(env_keys, guide_keys,
                                                                           hp, params)
        key = jax.random.split(key, num_envs)  # each table draws from its own key
    one_obs = tab.obs if num_envs == 1 else tab.obs[0]
    one_obs = c.store(one_obs, jnp.float32(0))  # the row's shape only
    example = transition(c, one_obs, jnp.int32(0), jnp.float32(0), one_obs, jnp.bool_(False),
                         done=jnp.bool_(False), guided=jnp.bool_(False), teacher=jnp.int32(0),
                         her=jnp.zeros(8, jnp.float32))
    learner = Learner(params=params, target_params=params, opt_state=opt_state,
                      target=schedules.target_init(hp.target_first), updates=jnp.int32(0))
    return TrainState(learner=learner, tables=tab, buffer=c.buffer.init(example), key=key,
                      env_steps=jnp.int32(0), episodes=jnp.int32(0),
                      jump=jump_init(hp) if c.config.guidance.jump_start else None)


def act(c: Components, tab: Table, x, params, hp: HParams, epsilon, key, scale, lead):
    """The behaviour policy of Algorithm 1 for one table and step: (action, new OU state,
    the teacher's action). `x` is `store(tab.obs, tab.aim)`, the network's input (computed once
    for acting and storing); `scale` (None for one table) multiplies this table's epsilon and
    OU sigma; `lead`: the teacher acts (a guided episode, or a jump-started one's first steps)."""
    ou_key, eps_key = jax.random.split(key)
    sigma = hp.ou_sigma if scale is None else hp.ou_sigma * scale
    epsilon = epsilon if scale is None else epsilon * scale
    ou = exploration.ou_step(tab.ou, ou_key, hp.ou_theta, sigma, hp.ou_dt,
                             repel=hp.ou_repel > 0.5)
    q = c.q_stored(params, x)
    greedy = jnp.argmax(q)
    noisy = c.env.project(c.grid[greedy] + ou.x, c.env_params)
    explore = exploration.epsilon_greedy(eps_key, q, epsilon)
    # epsilon_greedy returns argmax when it does not explore: swap in the noisy greedy one.
    behaviour = jnp.where(explore == greedy, noisy, explore)
    if c.advice_is_guide:  # the advice features hold this very action: no second search
        teacher = jnp.argmax(x[-NUM_ACTIONS:])
    else:
        teacher = c.guide.action(tab.env_state, tab.plan, tab.aim)
    action = jnp.where(lead, teacher, behaviour).astype(jnp.int32)
    return action, ou, teacher.astype(jnp.int32)


def table_step(c: Components, tab: Table, params, hp: HParams, epsilon, act_key, reset_key,
               guide_key, scale=None, horizon=None):
    """Act, step the table (auto-reset), and start the next episode where one ended:
    (table', transition, per-step outputs). `horizon`: the jump start's (None: off)."""
    x = c.store(tab.obs, tab.aim)
    lead = tab.guided if horizon is None else tab.guided | (tab.env_state.time < horizon)
    action, ou, teacher = act(c, tab, x, params, hp, epsilon, act_key, scale, lead)
    obs, env_state, reward, terminated, truncated, info = step_autoreset(
        c.env, reset_key, tab.env_state, action, c.env_params
    )
    done = terminated | truncated
    # final_obs is still this episode's: its aim. (After a strike the puck has moved, but a
    # terminal next state is never bootstrapped from.)
    her = None
    if c.config.task.her_prob > 0:  # a goal run's strike, for hindsight relabelling
        her = jnp.concatenate([info["achieved_goal"], jnp.stack([info["strike"], info["crosses"]]
                                                                ).astype(jnp.float32),
                               info["puck_vel_after"], info["strike_pos"]])
    stored = transition(c, x, action, reward, c.store(info["final_obs"], tab.aim), terminated,
                        done=done, guided=lead, teacher=teacher, her=her)
    episode_return = tab.episode_return + reward
    new_guided = jax.random.bernoulli(guide_key, hp.eps_p)
    guided = jnp.where(done, new_guided, tab.guided)
    plan = tab.plan
    if plan is not None:  # the oracle's guided episodes start on its layouts
        obs, env_state, s_plan = c.guide.start(guide_key, obs, env_state, done & new_guided)
        plan = jnp.where(done, s_plan, plan)
    new_tab = Table(
        env_state=env_state,
        obs=obs,
        ou=jax.tree.map(lambda x: jnp.where(done, 0.0, x), ou),
        guided=guided,
        episode_return=jnp.where(done, 0.0, episode_return),
        plan=plan,
        aim=tab.aim,  # the next episode's, where one started: step_tables searches it
    )
    # a goal run counts goals scored with the goal's skill
    out = dict(done=done, ret=episode_return, goal=info.get("is_success", info["goal"]))
    if horizon is not None:  # the jump start scores the learner's own (unguided) episodes
        out["guided"] = tab.guided
    return new_tab, stored, out


def new_aims(c: Components, tab: Table, done, params):
    """The aim of each table that starts a new episode; the search runs only at a step where
    some table's episode ended (a cond over all the tables: under an outer vmap over seeds it
    becomes a select, which searches at every step, once)."""
    search = c.search_aim if c.config.loop.num_envs == 1 else jax.vmap(c.search_aim, (0, None))
    return jax.lax.cond(jnp.any(done),
                        lambda: jnp.where(done, search(tab.env_state, params), tab.aim),
                        lambda: tab.aim)


def step_tables(c: Components, ts: TrainState, hp: HParams, epsilon):
    """Every table's step and its store: (tables', buffer', the tables' next keys, the
    learner's sampling key, per-step outputs)."""
    num_envs = c.config.loop.num_envs
    horizon = None if ts.jump is None else ts.jump.horizon
    if num_envs == 1:
        key, act_key, sample_key, reset_key, guide_key = jax.random.split(ts.key, 5)
        tab, stored, out = table_step(c, ts.tables, ts.learner.params, hp, epsilon, act_key,
                                      reset_key, guide_key, horizon=horizon)
        buf = c.buffer.add(ts.buffer, stored)
    else:
        keys = jax.vmap(lambda k: jax.random.split(k, 5))(ts.key)
        key, sample_key = keys[:, 0], keys[0, 2]  # the learner draws from table 0's key
        rank = jnp.arange(num_envs, dtype=jnp.float32) / (num_envs - 1)
        scale = jnp.exp(-hp.explore_spread * rank)
        tab, stored, out = jax.vmap(
            partial(table_step, c), in_axes=(0, None, None, None, 0, 0, 0, 0, None)
        )(ts.tables, ts.learner.params, hp, epsilon, keys[:, 1], keys[:, 3], keys[:, 4], scale,
          horizon)
        buf = c.buffer.add_batch(ts.buffer, stored)
    if c.search_aim is not None:
        tab = tab.replace(aim=new_aims(c, tab, out["done"], ts.learner.params))
    return tab, buf, key, sample_key, out


def loss_fn(c: Components, params, target_params, batch, discount, hp: HParams, demo_weight,
            distilling=False):
    """The double-DQN TD loss of a minibatch, plus `demo_weight` times the large-margin loss
    towards the teacher's action where imitation is on (Q-filtered where config.guidance.q_filter).
    `distilling` (traced, imitation on only): the imitation loss alone, no TD term."""
    cfg = c.config
    q_tm1 = c.q_stored(params, batch.obs)

    def td():
        q_t_online = c.q_stored(params, batch.next_obs)
        q_t_target = c.q_stored(target_params, batch.next_obs)
        discount_t = discount * (1.0 - batch.terminated.astype(jnp.float32))
        huber = float(cfg.network.huber_delta) or None
        per_example = jax.vmap(lambda *a: losses.double_q_loss(*a, huber_delta=huber))(
            q_tm1, batch.action, batch.reward, discount_t, q_t_target, q_t_online
        )
        return jnp.mean(per_example)

    if cfg.guidance.imitation == "off":
        return td()
    # the teacher's action must beat the others by a margin: on its own (guided) steps, whose
    # action it was, or on every step, by its stored label
    if cfg.guidance.imitation == "guided":
        label, demo = batch.action, batch.guided.astype(jnp.float32)
    else:
        label, demo = batch.teacher, jnp.ones_like(batch.reward)
    if batch.her is not None:  # a relabelled row's label is its original goal's: not imitated
        demo = demo * (1.0 - batch.her.astype(jnp.float32))
    if cfg.guidance.q_filter:
        q_critic = c.q_stored(target_params, batch.obs)
        demo = demo * jax.vmap(losses.q_filter)(q_critic, q_tm1, label)
    one = (partial(losses.large_margin_loss, margin=hp.demo_margin)
           if cfg.guidance.demo_loss == "margin" else losses.cross_entropy_loss)
    per_row = jax.vmap(one)(q_tm1, label)
    imitate = demo_weight * jnp.sum(demo * per_row) / jnp.maximum(jnp.sum(demo), 1)
    # In the distillation phase the TD term is not computed: a cond, which one seed's
    # program (the runner does not vmap a batch of one) branches on, and a batch of seeds
    # turns into a select of both.
    return jax.lax.cond(distilling, lambda: jnp.float32(0.0), td) + imitate


def relabel(c: Components, win: replay.Transition, last, key):
    """Hindsight relabelling (HER, Andrychowicz et al. 2017) of sampled windows [B, n]: a window
    whose episode ends inside it with a strike (at `last` [B]) is, with probability
    config.task.her_prob, given that strike's achieved goal in every observation, and the strike's
    reward becomes the one it earns against that goal (`goals.goal_reward`, the reward
    `compute_reward` gives). Returns (windows, relabelled [B] bool)."""
    rows = jnp.arange(last.shape[0])
    end = win.her[rows, last]
    eligible = win.terminated[rows, last] & (end[:, 2] > 0.5)
    chosen = eligible & (jax.random.uniform(key, last.shape) < c.config.task.her_prob)
    new_goal = end[:, :2]

    def regoal(obs):
        goal = jnp.where(chosen[:, None, None], new_goal[:, None, :], obs[..., -2:])
        return obs.at[..., -2:].set(goal)

    strike_r = jax.vmap(goals_lib.goal_reward, in_axes=(0, 0, 0, 0, 0, 0, None))(
        new_goal, new_goal, end[:, 2] > 0.5, end[:, 3] > 0.5, end[:, 4:6], end[:, 6:8],
        c.env_params.env)
    reward = win.reward.at[rows, last].set(jnp.where(chosen, strike_r, win.reward[rows, last]))
    return win.replace(obs=regoal(win.obs), next_obs=regoal(win.next_obs), reward=reward), chosen


def sample_batch(c: Components, buf, key, discount):
    """A minibatch and its discount. With n-step targets: the window's first transition with
    its reward replaced by the n-step return, the bootstrap obs, and a discount that already
    holds gamma^m (1 - terminated); `terminated` is then False so loss_fn keeps that discount.
    With hindsight relabelling (config.task.her_prob) the batch's `her` marks the rows relabelled;
    with config.task.mirror_prob that fraction of its rows is turned over (`skills.mirror_rows`)."""
    if c.config.task.mirror_prob > 0:  # (the key is split only then: other runs keep their bits)
        key, mirror_key = jax.random.split(key)
        batch, disc = _sample_batch(c, buf, key, discount)
        chosen = jax.random.uniform(mirror_key, batch.reward.shape) < c.config.task.mirror_prob
        return skills.mirror_rows(batch, chosen), disc
    return _sample_batch(c, buf, key, discount)


def _sample_batch(c: Components, buf, key, discount):
    n_step = c.config.replay.n_step
    her = c.config.task.her_prob > 0
    if her:
        key, her_key = jax.random.split(key)
    if n_step == 1:
        batch = c.buffer.sample(buf, key)
        if not her:
            return batch, discount
        win = jax.tree.map(lambda x: x[:, None], batch)
        win, chosen = relabel(c, win, jnp.zeros(batch.reward.shape, jnp.int32), her_key)
        return jax.tree.map(lambda x: x[:, 0], win).replace(her=chosen), discount
    win = c.buffer.sample_windows(buf, key, n_step, c.config.loop.num_envs)
    chosen = None
    if her:
        _, _, last = jax.vmap(losses.n_step_return, in_axes=(0, 0, 0, None))(
            win.reward, win.terminated, win.done, discount)
        win, chosen = relabel(c, win, last, her_key)
    g, disc, last = jax.vmap(losses.n_step_return, in_axes=(0, 0, 0, None))(
        win.reward, win.terminated, win.done, discount
    )
    rows = jnp.arange(g.shape[0])
    batch = replay.Transition(
        obs=win.obs[:, 0], action=win.action[:, 0], reward=g,
        next_obs=win.next_obs[rows, last], terminated=jnp.zeros_like(win.terminated[:, 0]),
        guided=None if win.guided is None else win.guided[:, 0],
        teacher=None if win.teacher is None else win.teacher[:, 0],
        her=chosen,
    )
    return batch, disc


def sgd_step(c: Components, params, target_params, opt_state, buf, hp: HParams, key,
             demo_weight, distilling=False):
    """One gradient step on a fresh minibatch: (params', opt_state', loss)."""
    batch, discount = sample_batch(c, buf, key, hp.discount)
    loss, grads = jax.value_and_grad(partial(loss_fn, c))(params, target_params, batch,
                                                          discount, hp, demo_weight, distilling)
    updates, opt_state = c.optimizer.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state, loss


def learn(c: Components, learner: Learner, buf, hp: HParams, key, env_steps, episodes):
    """updates_per_step gradient steps, each followed by the target schedule's check:
    (learner', mean loss). The learning rate is scaled towards lr_end over the run, and the
    imitation weight faded over demo_fade_steps; before distill_steps only imitation is learnt."""
    cfg = c.config
    demo_weight = schedules.fading_weight(env_steps, hp.demo_weight, hp.demo_fade_steps)
    distilling = env_steps < hp.distill_steps

    def one(lrn: Learner, k):
        params, opt_state, loss = sgd_step(c, lrn.params, lrn.target_params, lrn.opt_state, buf,
                                           hp, k, demo_weight, distilling)
        updates = lrn.updates + 1
        counter = updates if cfg.loop.target_unit == "updates" else episodes
        target, do_copy = schedules.target_update(lrn.target, counter, hp.target_growth,
                                                  hp.target_grow_every)
        target_params = jax.lax.cond(do_copy, lambda: params, lambda: lrn.target_params)
        return Learner(params, target_params, opt_state, target, updates), loss

    # lr_end = 1 gives a factor of exactly 1.0, so the paper's updates keep their bits.
    frac = jnp.minimum(env_steps.astype(jnp.float32) / cfg.loop.total_steps, 1.0)
    hyper = dict(learner.opt_state.hyperparams)
    hyper["learning_rate"] = jnp.asarray(hp.learning_rate * (1.0 + (hp.lr_end - 1.0) * frac),
                                         jnp.float32)
    learner = learner.replace(opt_state=learner.opt_state._replace(hyperparams=hyper))
    if cfg.loop.updates_per_step == 1:
        return one(learner, key)
    learner, loss = jax.lax.scan(one, learner, jax.random.split(key, cfg.loop.updates_per_step))
    return learner, jnp.mean(loss)


def train_step(c: Components, ts: TrainState, hp: HParams):
    """One scan step: every table acts and stores, then the learner learns once the buffer
    holds learning_starts transitions."""
    cfg = c.config
    epsilon = schedules.linear_epsilon(ts.env_steps, hp.epsilon_start, hp.epsilon_end,
                                       hp.epsilon_warmup)
    tab, buf, key, sample_key, out = step_tables(c, ts, hp, epsilon)
    env_steps = ts.env_steps + cfg.loop.num_envs
    episodes = ts.episodes + jnp.sum(out["done"]).astype(jnp.int32)
    # A cond: one seed's program (the runner does not vmap a batch of one) skips the update and
    # the copies a select would make of the parameters and optimiser state at every step; under
    # vmap it becomes that select, with the same bits (tests/reference/one_table.py's test runs
    # both).
    learning = env_steps >= cfg.loop.learning_starts
    if cfg.loop.learning_starts_episodes:
        learning = learning & (episodes >= cfg.loop.learning_starts_episodes)
    learner, loss = jax.lax.cond(
        learning, lambda: learn(c, ts.learner, buf, hp, sample_key, ts.env_steps, episodes),
        lambda: (ts.learner, jnp.float32(0.0)))
    jump = ts.jump
    if jump is not None:
        own = out["done"] & ~out.pop("guided")
        jump = jump.replace(total=jump.total + jnp.sum(jnp.where(own, out["ret"], 0.0)),
                            count=jump.count + jnp.sum(own).astype(jnp.int32))
    ts = TrainState(learner=learner, tables=tab, buffer=buf, key=key, env_steps=env_steps,
                    episodes=episodes, jump=jump)
    out = dict(**out, loss=jnp.where(learning, loss, 0.0), learning=learning,
               bad=learning & ~jnp.isfinite(loss), step=env_steps, epsilon=epsilon)
    return ts, out


def run_chunk(c: Components, ts: TrainState, hp: HParams):
    """config.scan_steps train steps under one `lax.scan`, and their summary."""
    ts, out = jax.lax.scan(lambda s, _: train_step(c, s, hp), ts, None,
                           length=c.config.scan_steps)
    if ts.jump is not None:
        ts = ts.replace(jump=jump_update(ts.jump, hp.jump_step, hp.jump_tolerance))
    metrics = ChunkMetrics(**summarize_chunk(out), epsilon=out["epsilon"][-1],
                           target_period=ts.learner.target.period,
                           target_copies=ts.learner.target.copies)
    return ts, metrics


def make_train(config: TrainConfig, env: StrikeEnv, env_params: EnvParams,
               oracle_plans=None) -> Trainer:
    """The trainer of `config`: its pieces bound to the run's static components (`oracle_plans`:
    teacher='oracle''s plans, see `make_guide`)."""
    c = make_components(config, env, env_params, oracle_plans)

    def greedy_action(params, obs):
        return jnp.argmax(c.q_values(params, obs)).astype(jnp.int32)

    def value(params, obs):
        return jnp.max(c.q_values(params, obs), axis=-1)

    # Plain functions rather than partial objects: tools that read a function's code (chex's
    # trace counter, inspect) take the trainer's pieces as they take any other function.
    def init_state(key, hp: HParams) -> TrainState:
        return init(c, key, hp)

    def chunk(ts: TrainState, hp: HParams):
        return run_chunk(c, ts, hp)

    return Trainer(config=c.config, env_params=env_params, init=init_state, run_chunk=chunk,
                   q_values=c.q_values, policy=greedy_action, value=value)


def train(config: TrainConfig, env: StrikeEnv, env_params: EnvParams):
    """`train(key, hparams) -> (TrainState, ChunkMetrics per chunk)`: the whole run as one pure
    function, for users who vmap or jit it themselves. Under `jax.shard_map` over a vmapped
    batch, pass `check_vma=False` (each shard runs alone): this JAX's varying-axes check refuses
    the batching of the learning gate's `lax.cond` (the bench's sharded layout does so)."""
    return whole_run(make_train(config, env, env_params))
