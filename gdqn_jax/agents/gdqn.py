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
`make_train` binds them to the run's components. What a setting changes is chosen once, in
`make_components`, as a small function on `Components` (the layout of the tables, the aim, the
teacher's labels, the imitation loss, a study's batch augmentation), so the ladder itself holds
few static branches.

Beyond the paper (each off by default, so the defaults are Algorithm 1 exactly):
- `num_envs` tables, stepped by one vmapped env call per scan step, each with its own key,
  guided flag, OU state and episode return; `updates_per_step` gradient steps per scan step.
  At num_envs = 1 the table has no leading axis and the program is the one-table one
  (`Layout`).
- `n_step` > 1: n-step double-DQN targets over windows of one table's consecutive transitions,
  cut exactly at a terminal (no bootstrap) or a truncation (bootstrap from the true final obs).
- `teacher`: the guide of the guided episodes (`Guide`): the paper's (Section 4.5), the aimed
  one, or the shipped oracle plans replayed on the fixed layouts.
- `loss` (with `imitation`, the rows the teacher labels): the TD loss, the imitation loss alone
  (a DAgger copy: no TD term in the program) or both (DQfD's large margin, or cross-entropy).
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

from gdqn_jax.agents import exploration, guard, learned_aim, losses, replay, schedules, skills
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
from gdqn_jax.agents.features import history_scale, make_features, obs_scale
from gdqn_jax.agents.hyper import build_hparams, checker
from gdqn_jax.agents.networks import QNetwork
from gdqn_jax.env import EnvParams, StrikeEnv, step_autoreset
from gdqn_jax.env.goals import GoalParams
from gdqn_jax.env.params import FIXED_NAMES, NUM_ACTIONS
from gdqn_jax.env.rollout import NO_OP
from gdqn_jax.env.state import observation, state_from_obs
from gdqn_jax.teachers import aimed, intercept, privileged, teacher_for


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
    demo_weight: jax.Array  # lambda of the imitation loss (with guidance.imitation)
    demo_margin: jax.Array  # its margin, in return units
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
# worth, so striking early still pays (docs/notes/learning-study.md records the comparison).
HPARAM_DEFAULTS: dict[str, dict[str, float]] = {
    "gdqn": dict(
        learning_rate=2.5e-4, discount=0.99, epsilon_start=1.0, epsilon_end=0.1,
        epsilon_warmup=10_000, eps_p=0.1, ou_theta=0.5, ou_sigma=5.0, ou_dt=0.05,
        ou_repel=0.0, demo_weight=1.0, demo_margin=10.0, target_first=200, target_growth=1.2,
        target_grow_every=1, rms_decay=0.999, rms_eps=1e-6, lr_end=1.0,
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
    need("demo_weight", lambda v: v >= 0, "must be non-negative")
    need("demo_margin", lambda v: v >= 0, "must be non-negative")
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
    # The Polyak average of params (LoopConfig.average_rate > 0), what the run ships; else None.
    average: Any = None

    @property
    def policy_params(self):
        """The weights the run evaluates and ships: the average where kept, else params."""
        return self.params if self.average is None else self.average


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
class TrainState:
    learner: Learner
    tables: Table
    buffer: replay.BufferState
    key: jax.Array  # one key, or with num_envs > 1 one per table [num_envs]
    env_steps: jax.Array  # int32, env steps of every table
    episodes: jax.Array  # int32, finished episodes

    # Read-only views by the flat names the runner, the tests and users' code read.
    params = property(lambda self: self.learner.params)
    policy_params = property(lambda self: self.learner.policy_params)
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
    net = QNetwork(hidden=tuple(config.network.hidden), num_actions=NUM_ACTIONS)
    if config.network.features == "raw":  # the paper's input, scaled inside the network (as always)
        scale = obs_scale(env_params)
        if config.task.history:  # the observation's history after it
            scale = jnp.concatenate([scale, history_scale(env_params)])

        def q_values(params, obs):
            return net.apply(params, obs, scale)
    elif config.network.features == "learned_aim":  # the aim network inside, on the raw observation
        net = learned_aim.AimedQNetwork(
            features=make_features("learned_aim", env_params), env_params=env_params,
            hidden=tuple(config.network.hidden), num_actions=NUM_ACTIONS,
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
    (obs, env_state, plan); only the oracle's moves a guided episode onto one of its layouts.
    `restart(key, obs, env_state, plan, done, guided)`: the same at an auto-reset, where `done`
    (obs, env_state, plan) for the next episode."""

    action: Callable
    start: Callable
    restart: Callable = None


def _start_anywhere(key, obs, env_state, guided):
    return obs, env_state, None


def _restart_anywhere(key, obs, env_state, plan, done, guided):
    return obs, env_state, plan


def make_guide(config: TrainConfig, env: StrikeEnv, env_params: EnvParams,
               oracle_plans=None) -> Guide:
    """"paper": the Section 4.5 teacher (head for the puck at top speed). "aimed": the aimed
    teacher of `gdqn_jax.teachers.aimed` (comes round onto the puck-goal line at full diagonal
    speed). "intercept": `gdqn_jax.teachers.intercept`, the aimed strike where the nominal model
    predicts a moving puck will be, planned from the observation the learner sees. "privileged":
    `gdqn_jax.teachers.privileged`, the same teacher told the true state and the episode's
    world (a teacher for training: its copy is imitation of a planner with the right model).
    "oracle": the
    shipped oracle plans of the preset's fixed layouts, replayed open loop; a guided episode
    then starts on one of those layouts (`plan` is its index). The plans
    are passed in (`oracle_plans`: {fixed layout: {"actions", "puck_xy"}}, as
    `oracle.shipped_oracle_plans(preset)` reads them; `registry.make_train` passes them)."""
    if config.guidance.teacher == "paper":
        teacher = teacher_for(env)
        return Guide(lambda state, plan, aim=None: teacher(state, env_params),
                     _start_anywhere, _restart_anywhere)
    if config.guidance.teacher == "aimed":
        bonus, search = float(config.guidance.aim_goal_bonus), config.guidance.aim_search
        margin = float(config.guidance.aim_margin)
        return Guide(lambda state, plan, aim=None: aimed.aimed_teacher_action(
            state, env_params, bonus, aim, search, margin), _start_anywhere, _restart_anywhere)
    if config.guidance.teacher == "intercept":  # it plans from the (noisy) observation
        bonus = float(config.guidance.aim_goal_bonus)
        return Guide(lambda state, plan, aim=None: intercept.intercept_teacher_action(
            state_from_obs(observation(state)), env_params, bonus), _start_anywhere,
            _restart_anywhere)
    if config.guidance.teacher == "privileged":  # the true state and the episode's world
        bonus = float(config.guidance.aim_goal_bonus)
        return Guide(lambda state, plan, aim=None: privileged.privileged_action(
            state, env_params, bonus), _start_anywhere, _restart_anywhere)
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

    def restart(key, obs, env_state, plan, done, guided):
        obs, env_state, s_plan = start(key, obs, env_state, done & guided)
        return obs, env_state, jnp.where(done, s_plan, plan)

    return Guide(action, start, restart)


class Layout(NamedTuple):
    """How the tables sit in the state. One table has no leading axis and draws from the run's
    key as the paper's one-table program always did (tests/reference/one_table.py holds it to
    those bits); N tables sit on a leading [N] axis under one vmap, each with its own key."""

    init_keys: Callable  # (env_key, guide_key, key) -> the tables' env keys, guide keys, key(s)
    over: Callable  # (f, in_axes) -> f over the tables
    # the tables' key(s) -> (next key(s), act, sample (the learner's: table 0's), reset, guide)
    step_keys: Callable
    add: Callable  # (buffer state, the tables' transitions) -> buffer state
    first: Callable  # a leaf of the tables -> table 0's


def make_layout(num_envs: int, buffer: replay.Replay) -> Layout:
    if num_envs == 1:
        return Layout(init_keys=lambda env_key, guide_key, key: (env_key, guide_key, key),
                      over=lambda f, in_axes: f,
                      step_keys=lambda key: tuple(jax.random.split(key, 5)),
                      add=buffer.add, first=lambda x: x)

    def step_keys(keys):
        keys = jax.vmap(lambda k: jax.random.split(k, 5))(keys)
        return keys[:, 0], keys[:, 1], keys[0, 2], keys[:, 3], keys[:, 4]

    return Layout(
        init_keys=lambda env_key, guide_key, key: tuple(
            jax.random.split(k, num_envs) for k in (env_key, guide_key, key)),
        over=lambda f, in_axes: jax.vmap(f, in_axes), step_keys=step_keys,
        add=buffer.add_batch, first=lambda x: x[0])


class Augment(NamedTuple):
    """A transform of each sampled minibatch (a study's hook; the identity by default):
    `split(key) -> (sampling key, its own key or None)`, `apply(batch, key) -> batch`."""

    split: Callable
    apply: Callable


NO_AUGMENT = Augment(split=lambda key: (key, None), apply=lambda batch, key: batch)


def mirror_augment(prob: float) -> Augment:
    """The mirror augmentation of a goal run (task.mirror_prob): a fraction `prob` of each
    minibatch's rows turned over y -> -y (`skills.mirror_rows`)."""
    def apply(batch, key):
        return skills.mirror_rows(batch, jax.random.uniform(key, batch.reward.shape) < prob)

    return Augment(split=lambda key: tuple(jax.random.split(key)), apply=apply)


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
    # (env_state) -> the episode's aim for the table's puck; None where nothing uses one
    search_aim: Callable
    # (tables, done) -> the tables' aims, searched again where an episode ended
    renew_aims: Callable
    buffer: replay.Replay
    optimizer: optax.GradientTransformation
    grid: jax.Array  # the 5x5 action grid's accelerations
    guide: Guide
    # (table, x) -> the teacher's action; with features="advice" and the aimed teacher the
    # features hold the guide's own action (the observation holds the state exactly), so acting
    # reads it instead of searching again
    teacher_action: Callable
    # (key, params) -> params: the learned aim fitted to its teacher before training
    fit_params: Callable
    # (batch) -> (label [B], weight [B]): the teacher's labels and the rows imitated
    labels: Callable
    demo_loss: Callable  # (q [25], label, margin) -> the imitation loss of one row
    columns: frozenset  # the optional Transition leaves the buffer stores
    layout: Layout
    augment: Augment


def _search_aim(config: TrainConfig, env_params) -> Callable | None:
    """(env_state) -> the aim the aimed teacher and the aim features fly, searched at each
    episode's reset; None where nothing uses one."""
    if isinstance(env_params, GoalParams):
        return skills.search_aim(config, env_params) if config.guidance.teacher == "aimed" \
            else None
    if config.network.features in ("aim", "advice") or config.guidance.teacher == "aimed":
        return lambda env_state: aimed.aim(
            env_state.puck_pos, env_params, config.guidance.aim_goal_bonus,
            config.guidance.aim_search, float(config.guidance.aim_margin))
    return None


def _aim_fit(config: TrainConfig, env_params) -> Callable:
    """(key, params) -> params with the learned aim fitted to its teacher (features=learned_aim;
    the identity elsewhere). The key is the network's: the fit draws from fold_in(key, 1)."""
    net, guide = config.network, config.guidance
    if net.features != "learned_aim":
        return lambda key, params: params

    def fit(key, params):
        fit_key = jax.random.fold_in(key, 1)
        if isinstance(env_params, GoalParams):
            aim = skills.fit_goal_aim(fit_key, params["params"]["aim"], env_params.env,
                                      guide.aim_goal_bonus, bool(net.aim_symmetric),
                                      env_params.reward)
        else:
            aim = learned_aim.fit_aim(fit_key, params["params"]["aim"], env_params,
                                      guide.aim_goal_bonus, guide.aim_search, guide.aim_margin,
                                      int(net.aim_fit_pucks), int(net.aim_fit_steps),
                                      bool(net.aim_symmetric))
        return {**params, "params": {**params["params"], "aim": aim}}

    return fit


def make_components(config: TrainConfig, env: StrikeEnv, env_params: EnvParams,
                    oracle_plans=None) -> Components:
    config = config.validate()
    net, q_values = make_q_network(config, env_params)
    guidance = config.guidance
    if isinstance(env_params, GoalParams):  # the goal-conditioned task (agents/skills.py)
        store, q_stored = (lambda obs, aim: obs), q_values
        guide = Guide(skills.guide_action(config, env, env_params), _start_anywhere,
                      _restart_anywhere)
    elif config.network.features in ("raw", "learned_aim"):  # the buffer holds the raw obs
        store, q_stored = (lambda obs, aim: obs), q_values
        guide = make_guide(config, env, env_params, oracle_plans)
    else:
        features = make_features(config.network.features, env_params, guidance.aim_goal_bonus,
                                 guidance.aim_search, guidance.aim_margin)
        store = features if config.network.features in ("aim", "advice") else (
            lambda obs, aim: features(obs))
        q_stored = net.apply
        guide = make_guide(config, env, env_params, oracle_plans)
    buffer = replay.make_replay(config.replay.buffer_size, config.replay.batch_size)
    layout = make_layout(config.loop.num_envs, buffer)
    search_aim = _search_aim(config, env_params)
    if search_aim is None:  # no aim to carry
        search_aim, renew_aims = (lambda env_state: None), (lambda tab, done: tab.aim)
    else:
        search = layout.over(search_aim, (0,))

        def renew_aims(tab, done):
            # only at a step where some table's episode ended (a cond over all the tables:
            # under an outer vmap over seeds it becomes a select, which searches every step)
            return jax.lax.cond(jnp.any(done),
                                lambda: jnp.where(done, search(tab.env_state), tab.aim),
                                lambda: tab.aim)
    if config.network.features == "advice" and guidance.teacher == "aimed":
        teacher_action = lambda tab, x: jnp.argmax(x[-NUM_ACTIONS:])
    else:
        teacher_action = lambda tab, x: guide.action(tab.env_state, tab.plan, tab.aim)
    # the teacher's action must beat the others: on its own (guided) steps, whose action it
    # was, or on every step, by its stored label
    if guidance.imitation == "guided":
        labels = lambda batch: (batch.action, batch.guided.astype(jnp.float32))
    else:
        labels = lambda batch: (batch.teacher, jnp.ones_like(batch.reward))
    if guidance.demo_loss == "margin":
        demo_loss = lambda q, label, margin: losses.large_margin_loss(q, label, margin)
    else:
        demo_loss = lambda q, label, margin: losses.cross_entropy_loss(q, label)
    columns = {"done"} if config.replay.n_step > 1 else set()
    columns |= {"guided"} if guidance.imitation != "off" else set()
    columns |= {"teacher"} if guidance.imitation == "every" else set()
    return Components(
        config=config, env=env, env_params=env_params, net=net, q_values=q_values, store=store,
        q_stored=q_stored, search_aim=search_aim, renew_aims=renew_aims, buffer=buffer,
        optimizer=make_optimizer(), grid=env.action_grid(env_params), guide=guide,
        teacher_action=teacher_action, fit_params=_aim_fit(config, env_params), labels=labels,
        demo_loss=demo_loss, columns=frozenset(columns), layout=layout,
        augment=mirror_augment(config.task.mirror_prob) if config.task.mirror_prob > 0
        else NO_AUGMENT)


def set_opt_hparams(opt_state, hp: HParams):
    """Write the traced RMSProp settings into the inject_hyperparams state."""
    hyper = dict(opt_state.hyperparams)
    hyper["learning_rate"] = jnp.asarray(hp.learning_rate, jnp.float32)
    hyper["decay"] = jnp.asarray(hp.rms_decay, jnp.float32)
    hyper["eps"] = jnp.asarray(hp.rms_eps, jnp.float32)
    return opt_state._replace(hyperparams=hyper)


def transition(c: Components, obs, action, reward, next_obs, terminated,
               **optional) -> replay.Transition:
    """The stored transition, with the optional leaves the config stores (`c.columns`) and None
    (no leaf, no buffer column) elsewhere: `done` for n-step windows, `guided` for imitation of
    the teacher's own steps, `teacher` (its action) for imitation on every step."""
    return replay.Transition(obs=obs, action=action, reward=reward, next_obs=next_obs,
                             terminated=terminated,
                             **{k: v if k in c.columns else None for k, v in optional.items()})


def init_table(c: Components, env_key, guide_key, hp: HParams) -> Table:
    obs, env_state = c.env.reset(env_key, c.env_params)
    guided = jax.random.bernoulli(guide_key, hp.eps_p)
    obs, env_state, plan = c.guide.start(guide_key, obs, env_state, guided)
    return Table(env_state, obs, exploration.ou_init(2), guided, jnp.float32(0), plan,
                 c.search_aim(env_state))


def init(c: Components, key, hp: HParams) -> TrainState:
    key, net_key, env_key = jax.random.split(key, 3)
    params = c.net.init(net_key, c.store(jnp.zeros(c.env.obs_size, jnp.float32),
                                         jnp.float32(0)))
    params = c.fit_params(net_key, params)  # a learned aim is fitted first, then frozen
    opt_state = set_opt_hparams(c.optimizer.init(params), hp)
    key, guide_key = jax.random.split(key)
    env_keys, guide_keys, key = c.layout.init_keys(env_key, guide_key, key)
    tab = c.layout.over(partial(init_table, c), (0, 0, None))(env_keys, guide_keys, hp)
    one_obs = c.store(c.layout.first(tab.obs), jnp.float32(0))  # the row's shape only
    example = transition(c, one_obs, jnp.int32(0), jnp.float32(0), one_obs, jnp.bool_(False),
                         done=jnp.bool_(False), guided=jnp.bool_(False), teacher=jnp.int32(0))
    learner = Learner(params=params, target_params=params, opt_state=opt_state,
                      target=schedules.target_init(hp.target_first), updates=jnp.int32(0),
                      average=params if c.config.loop.average_rate > 0 else None)
    return TrainState(learner=learner, tables=tab, buffer=c.buffer.init(example), key=key,
                      env_steps=jnp.int32(0), episodes=jnp.int32(0))


def act(c: Components, tab: Table, x, params, hp: HParams, epsilon, key):
    """The behaviour policy of Algorithm 1 for one table and step: (action, new OU state,
    the teacher's action). `x` is `store(tab.obs, tab.aim)`, the network's input (computed once
    for acting and storing); in a guided episode the teacher acts."""
    ou_key, eps_key = jax.random.split(key)
    ou = exploration.ou_step(tab.ou, ou_key, hp.ou_theta, hp.ou_sigma, hp.ou_dt,
                             repel=hp.ou_repel > 0.5)
    q = c.q_stored(params, x)
    greedy = jnp.argmax(q)
    noisy = c.env.project(c.grid[greedy] + ou.x, c.env_params)
    explore = exploration.epsilon_greedy(eps_key, q, epsilon)
    # epsilon_greedy returns argmax when it does not explore: swap in the noisy greedy one.
    behaviour = jnp.where(explore == greedy, noisy, explore)
    teacher = c.teacher_action(tab, x)
    action = jnp.where(tab.guided, teacher, behaviour).astype(jnp.int32)
    return action, ou, teacher.astype(jnp.int32)


def table_step(c: Components, tab: Table, params, hp: HParams, epsilon, act_key, reset_key,
               guide_key):
    """Act, step the table (auto-reset), and start the next episode where one ended:
    (table', transition, per-step outputs)."""
    x = c.store(tab.obs, tab.aim)
    action, ou, teacher = act(c, tab, x, params, hp, epsilon, act_key)
    obs, env_state, reward, terminated, truncated, info = step_autoreset(
        c.env, reset_key, tab.env_state, action, c.env_params
    )
    done = terminated | truncated
    # final_obs is still this episode's: its aim. (After a strike the puck has moved, but a
    # terminal next state is never bootstrapped from.)
    stored = transition(c, x, action, reward, c.store(info["final_obs"], tab.aim), terminated,
                        done=done, guided=tab.guided, teacher=teacher)
    episode_return = tab.episode_return + reward
    new_guided = jax.random.bernoulli(guide_key, hp.eps_p)
    # the oracle's guided episodes start on its layouts
    obs, env_state, plan = c.guide.restart(guide_key, obs, env_state, tab.plan, done, new_guided)
    new_tab = Table(
        env_state=env_state,
        obs=obs,
        ou=jax.tree.map(lambda x: jnp.where(done, 0.0, x), ou),
        guided=jnp.where(done, new_guided, tab.guided),
        episode_return=jnp.where(done, 0.0, episode_return),
        plan=plan,
        aim=tab.aim,  # the next episode's, where one started: step_tables searches it
    )
    # a goal run counts goals scored with the goal's skill
    out = dict(done=done, ret=episode_return, goal=info.get("is_success", info["goal"]))
    return new_tab, stored, out


def step_tables(c: Components, ts: TrainState, hp: HParams, epsilon):
    """Every table's step and its store: (tables', buffer', the tables' next keys, the
    learner's sampling key, per-step outputs)."""
    key, act_key, sample_key, reset_key, guide_key = c.layout.step_keys(ts.key)
    tab, stored, out = c.layout.over(partial(table_step, c), (0, None, None, None, 0, 0, 0))(
        ts.tables, ts.learner.params, hp, epsilon, act_key, reset_key, guide_key)
    buf = c.layout.add(ts.buffer, stored)
    tab = tab.replace(aim=c.renew_aims(tab, out["done"]))
    return tab, buf, key, sample_key, out


def td_loss(c: Components, params, target_params, batch, discount, q_tm1):
    """The double-DQN TD loss of a minibatch (its mean)."""
    q_t_online = c.q_stored(params, batch.next_obs)
    q_t_target = c.q_stored(target_params, batch.next_obs)
    discount_t = discount * (1.0 - batch.terminated.astype(jnp.float32))
    per_example = jax.vmap(losses.double_q_loss)(q_tm1, batch.action, batch.reward, discount_t,
                                                 q_t_target, q_t_online)
    return jnp.mean(per_example)


def imitation_loss(c: Components, batch, hp: HParams, q_tm1):
    """demo_weight times the mean imitation loss (large margin or cross-entropy, towards the
    teacher's label) over the rows imitated."""
    label, demo = c.labels(batch)
    per_row = jax.vmap(c.demo_loss, in_axes=(0, 0, None))(q_tm1, label, hp.demo_margin)
    return hp.demo_weight * jnp.sum(demo * per_row) / jnp.maximum(jnp.sum(demo), 1)


def loss_fn(c: Components, params, target_params, batch, discount, hp: HParams):
    """The loss of guidance.loss: the TD loss, the imitation loss alone (no TD term is
    computed: a DAgger copy), or their sum."""
    q_tm1 = c.q_stored(params, batch.obs)
    if c.config.guidance.loss == "imitation":
        return imitation_loss(c, batch, hp, q_tm1)
    td = td_loss(c, params, target_params, batch, discount, q_tm1)
    if c.config.guidance.loss == "td":
        return td
    return td + imitation_loss(c, batch, hp, q_tm1)


def sample_batch(c: Components, buf, key, discount):
    """A minibatch and its discount. With n-step targets: the window's first transition with
    its reward replaced by the n-step return, the bootstrap obs, and a discount that already
    holds gamma^m (1 - terminated); `terminated` is then False so loss_fn keeps that discount.
    Then the study's augmentation, if any (`c.augment`)."""
    key, augment_key = c.augment.split(key)
    n_step = c.config.replay.n_step
    if n_step == 1:
        return c.augment.apply(c.buffer.sample(buf, key), augment_key), discount
    win = c.buffer.sample_windows(buf, key, n_step, c.config.loop.num_envs)
    g, disc, last = jax.vmap(losses.n_step_return, in_axes=(0, 0, 0, None))(
        win.reward, win.terminated, win.done, discount
    )
    rows = jnp.arange(g.shape[0])
    batch = replay.Transition(
        obs=win.obs[:, 0], action=win.action[:, 0], reward=g,
        next_obs=win.next_obs[rows, last], terminated=jnp.zeros_like(win.terminated[:, 0]),
        guided=None if win.guided is None else win.guided[:, 0],
        teacher=None if win.teacher is None else win.teacher[:, 0],
    )
    return c.augment.apply(batch, augment_key), disc


def sgd_step(c: Components, params, target_params, opt_state, buf, hp: HParams, key):
    """One gradient step on a fresh minibatch: (params', opt_state', loss)."""
    batch, discount = sample_batch(c, buf, key, hp.discount)
    loss, grads = jax.value_and_grad(partial(loss_fn, c))(params, target_params, batch,
                                                          discount, hp)
    updates, opt_state = c.optimizer.update(grads, opt_state, params)
    return optax.apply_updates(params, updates), opt_state, loss


def learn(c: Components, learner: Learner, buf, hp: HParams, key, env_steps, episodes):
    """updates_per_step gradient steps, each followed by the target schedule's check:
    (learner', mean loss). The learning rate is scaled towards lr_end over the run."""
    cfg = c.config

    def one(lrn: Learner, k):
        params, opt_state, loss = sgd_step(c, lrn.params, lrn.target_params, lrn.opt_state, buf,
                                           hp, k)
        updates = lrn.updates + 1
        counter = updates if cfg.loop.target_unit == "updates" else episodes
        target, do_copy = schedules.target_update(lrn.target, counter, hp.target_growth,
                                                  hp.target_grow_every)
        target_params = jax.lax.cond(do_copy, lambda: params, lambda: lrn.target_params)
        average = lrn.average if lrn.average is None else optax.incremental_update(
            params, lrn.average, cfg.loop.average_rate)
        return Learner(params, target_params, opt_state, target, updates, average), loss

    # lr_end = 1 gives a factor of exactly 1.0, so the paper's updates keep their bits.
    frac = jnp.minimum(env_steps.astype(jnp.float32) / cfg.loop.total_steps, 1.0)
    hyper = dict(learner.opt_state.hyperparams)
    hyper["learning_rate"] = jnp.asarray(hp.learning_rate * (1.0 + (hp.lr_end - 1.0) * frac),
                                         jnp.float32)
    learner = learner.replace(opt_state=learner.opt_state._replace(hyperparams=hyper))
    if cfg.loop.updates_per_step == 1:
        return one(learner, key)
    learner, loss = jax.lax.scan(one, learner,
                                 jax.random.split(key, cfg.loop.updates_per_step))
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
    # both). learning_starts_episodes = 0 makes the second condition true from the start.
    learning = (env_steps >= cfg.loop.learning_starts) & (
        episodes >= cfg.loop.learning_starts_episodes)
    learner, loss = jax.lax.cond(
        learning, lambda: learn(c, ts.learner, buf, hp, sample_key, ts.env_steps, episodes),
        lambda: (ts.learner, jnp.float32(0.0)))
    ts = TrainState(learner=learner, tables=tab, buffer=buf, key=key, env_steps=env_steps,
                    episodes=episodes)
    out = dict(**out, loss=jnp.where(learning, loss, 0.0), learning=learning,
               bad=learning & ~jnp.isfinite(loss), step=env_steps, epsilon=epsilon)
    return ts, out


def run_chunk(c: Components, ts: TrainState, hp: HParams):
    """config.scan_steps train steps under one `lax.scan`, and their summary."""
    ts, out = jax.lax.scan(lambda s, _: train_step(c, s, hp), ts, None,
                           length=c.config.scan_steps)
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

    if c.config.network.policy == "guarded":  # the argmax short of the back wall
        table = env_params.env if hasattr(env_params, "goals") else env_params  # EnvParams

        def greedy_action(params, obs):
            return guard.guarded_argmax(c.q_values(params, obs), obs, table)

    if c.config.network.policy == "aim_controller":  # what the run ships, and is scored as
        symmetric = bool(c.config.network.aim_symmetric)

        def greedy_action(params, obs):
            return learned_aim.aim_controller(params, env_params, False, symmetric)(obs)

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
