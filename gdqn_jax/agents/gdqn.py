"""Guided DQN (the paper's Algorithm 1) and its ablations down to plain double DQN.

The whole loop (acting, env stepping with auto-reset, storing, sampling, the update and the
target schedule) is one `lax.scan` per chunk. `make_train(config, env)` closes over the static
`TrainConfig`; everything in `HParams` is traced, so seeds and hyper-parameters vmap in one
program. One env step, then one gradient step, as in Algorithm 1.

Acting (Algorithm 1, lines 9-13): in a guided episode (probability eps_p, drawn at each episode
start) a_t = P_A{pi(s_t)}; otherwise with probability epsilon a uniform action, else
a_t = P_A{A[argmax_a Q(s_t, a)] + n_t} with n_t an Ornstein-Uhlenbeck process reset each episode.

Update: y = r + gamma (1 - terminated) Q_target(s', argmax_a Q(s', a)) (double DQN); a truncated
step bootstraps. Every C updates theta^- <- theta and C <- C * C_r (Section 4.6).

Beyond the paper (each off by default, so the defaults are Algorithm 1 exactly):
- `num_envs` tables, stepped by one vmapped env call per scan step, each with its own key,
  guided flag, OU state and episode return; `updates_per_step` gradient steps per scan step.
  At num_envs = 1 the state has no table axis and the program is the one-table one.
- `n_step` > 1: n-step double-DQN targets over windows of one table's consecutive transitions,
  cut exactly at a terminal (no bootstrap) or a truncation (bootstrap from the true final obs).
- `teacher`: the guide of the guided episodes, the paper's (Section 4.5), the aimed one, or the
  shipped oracle plans replayed on the fixed layouts.
- `features`: the Q-network's input, the raw observation or it with geometric (or aim, or aim
  and the aimed teacher's advised action) features computed from it
  (`gdqn_jax.agents.features`); the buffer then stores the features. The aim these features
  and the aimed teacher use depends on the puck at rest alone: each table searches it at its
  episode's reset and carries it (`TrainState.aim`).
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from gdqn_jax.agents import exploration, losses, replay, schedules
from gdqn_jax.agents.features import FEATURES, make_features, obs_scale
from gdqn_jax.agents.hyper import build_hparams, checker
from gdqn_jax.agents.networks import QNetwork
from gdqn_jax.env import EnvParams, StrikeEnv, aimed, step_autoreset
from gdqn_jax.env.params import FIXED_NAMES, NUM_ACTIONS, OBS_SIZE
from gdqn_jax.oracle.planner import NO_OP
from gdqn_jax.oracle.results import shipped_oracle_plans


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Static settings: shapes, loop lengths and switches that change the compiled program."""

    algo: str = "gdqn"
    preset: str = "paper"
    total_steps: int = 300_000
    chunk_steps: int = 10_000
    buffer_size: int = 200_000
    batch_size: int = 64
    hidden: tuple[int, ...] = (100, 100, 40)
    learning_starts: int = 1_000  # env steps stored before the first update
    target_unit: str = "updates"  # what the target period counts: "updates" or "episodes"
    learning_starts_episodes: int = 0  # also wait for this many finished episodes (authors: 5)
    num_envs: int = 1  # tables stepped together; N transitions stored per scan step
    updates_per_step: int = 1  # gradient steps per scan step (of num_envs env steps)
    n_step: int = 1  # n-step targets (1: the paper's one-step double-DQN target)
    teacher: str = "paper"  # the guide: "paper" (Section 4.5), "aimed" or "oracle"
    # DQfD's large-margin loss towards the teacher's action: 0 off, 1 on the guided (teacher's)
    # steps, 2 on every step (the teacher labels the learner's own states too, as in DAgger)
    imitation: int = 0
    layer_norm: bool = False  # LayerNorm in the Q-network's hidden layers
    huber_delta: float = 0.0  # > 0: a Huber TD loss with this delta (0: the paper's squared)
    features: str = "raw"  # the Q-network's input: "raw", "geom", "aim" or "advice" (features.py)
    # The aimed teacher and the aim features prefer a goal to a harder near miss worth up to this
    # much more return (0: the env's reward alone; 100: a goal from every layout it can score).
    aim_goal_bonus: float = 0.0
    num_eval_layouts: int = 256
    eval_seed: int = 2024  # the fixed evaluation layouts are the same for every seed
    env_overrides: tuple[tuple[str, float], ...] = ()

    def validate(self) -> TrainConfig:
        def need(cond, name, what):
            if not cond:
                raise ValueError(f"TrainConfig.{name} = {getattr(self, name)!r}: {what}")

        need(self.algo in ("gdqn", "ddqn", "ddpg"), "algo", "choose 'gdqn', 'ddqn' or 'ddpg'")
        for name in ("total_steps", "chunk_steps", "buffer_size", "batch_size",
                     "num_eval_layouts", "num_envs", "updates_per_step", "n_step"):
            value = getattr(self, name)
            need(isinstance(value, int) and not isinstance(value, bool) and value > 0, name,
                 "must be a positive integer")
        need(self.total_steps % self.chunk_steps == 0, "total_steps",
             f"must be a multiple of chunk_steps ({self.chunk_steps})")
        need(self.chunk_steps % self.num_envs == 0, "chunk_steps",
             f"must be a multiple of num_envs ({self.num_envs}): a chunk counts every table's "
             "env steps")
        need(self.buffer_size % self.num_envs == 0, "buffer_size",
             f"must be a multiple of num_envs ({self.num_envs}), so each table keeps its slots")
        need(isinstance(self.learning_starts_episodes, int)
             and self.learning_starts_episodes >= 0, "learning_starts_episodes",
             "must be a non-negative integer")
        need(self.teacher in TEACHERS, "teacher", f"choose one of {list(TEACHERS)}")
        need(self.imitation in (0, 1, 2), "imitation",
             "must be 0 (off), 1 (the guided steps) or 2 (every step)")
        need(self.layer_norm in (False, True, 0, 1), "layer_norm", "must be 0 or 1")
        need(isinstance(self.huber_delta, int | float) and self.huber_delta >= 0, "huber_delta",
             "must be a non-negative number (0: squared loss)")
        need(self.features in FEATURES, "features", f"choose one of {list(FEATURES)}")
        need(isinstance(self.aim_goal_bonus, int | float) and not isinstance(
            self.aim_goal_bonus, bool) and self.aim_goal_bonus >= 0, "aim_goal_bonus",
            "must be a non-negative number")
        if self.algo == "ddpg":
            for name, plain in (("num_envs", 1), ("updates_per_step", 1), ("n_step", 1),
                                ("teacher", "paper"), ("learning_starts_episodes", 0),
                                ("imitation", False), ("layer_norm", False),
                                ("huber_delta", 0.0), ("features", "raw"),
                                ("aim_goal_bonus", 0.0)):
                need(getattr(self, name) == plain, name, f"DDPG supports only {plain!r}")
        need(self.batch_size <= self.buffer_size, "batch_size", "larger than the buffer")
        need(isinstance(self.learning_starts, int) and self.learning_starts >= self.batch_size,
             "learning_starts", f"must be an integer >= batch_size ({self.batch_size})")
        reach = (self.n_step - 1) * self.num_envs
        need(self.learning_starts > reach, "learning_starts",
             f"must exceed (n_step - 1) * num_envs = {reach}, so full n-step windows exist")
        need(self.buffer_size > reach, "buffer_size",
             f"must exceed (n_step - 1) * num_envs = {reach}")
        need(self.target_unit in ("updates", "episodes"), "target_unit",
             "choose 'updates' or 'episodes'")
        need(len(self.hidden) > 0 and all(int(h) > 0 for h in self.hidden), "hidden",
             "hidden sizes must be positive")
        return self

    @property
    def num_chunks(self) -> int:
        return self.total_steps // self.chunk_steps

    @property
    def scan_steps(self) -> int:
        """Scan steps per chunk: each steps every table once."""
        return self.chunk_steps // self.num_envs


TEACHERS = ("paper", "aimed", "oracle")


@struct.dataclass
class HParams:
    """Traced hyper-parameters: a sweep is a vmap over a batch of these, not a recompile."""

    learning_rate: jax.Array
    discount: jax.Array
    epsilon_start: jax.Array
    epsilon_end: jax.Array
    epsilon_warmup: jax.Array  # env steps of the linear ramp start -> end (0: constant end)
    eps_p: jax.Array  # probability that an episode is played by the teacher
    ou_theta: jax.Array
    ou_sigma: jax.Array  # 0 switches the local exploration off
    ou_dt: jax.Array
    ou_repel: jax.Array  # 1: the authors' mean-repelling update x += theta (x - mu) dt
    # With num_envs > 1, table k explores with epsilon and OU sigma scaled by
    # exp(-explore_spread k / (N - 1)) (Ape-X style: some tables near greedy, some wide); 0: all
    # tables alike.
    explore_spread: jax.Array
    demo_weight: jax.Array  # lambda of the imitation loss (with TrainConfig.imitation)
    demo_margin: jax.Array  # its margin, in return units
    target_first: jax.Array  # the first target period C_0 (in target_unit)
    target_growth: jax.Array  # C_r; 1 gives the fixed period of DQN
    target_grow_every: jax.Array  # grow C only at every k-th copy (the authors' code: 2)
    rms_decay: jax.Array
    rms_eps: jax.Array
    # The learning rate's factor at the end of the run (config.total_steps), reached linearly in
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
        ou_repel=0.0, explore_spread=0.0, demo_weight=1.0, demo_margin=10.0, target_first=200,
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
    need("target_first", lambda v: v >= 1, "must be at least 1")
    need("target_growth", lambda v: v >= 1, "C_r must be >= 1")
    need("target_grow_every", lambda v: (v >= 1) & (v == np.round(v)), "a positive integer")
    need("rms_decay", lambda v: (v > 0) & (v < 1), "must lie in (0, 1)")
    need("rms_eps", lambda v: v > 0, "must be positive")
    need("lr_end", lambda v: (v >= 0) & (v <= 1), "a fraction of the rate must lie in [0, 1]")
    return hp


@struct.dataclass
class TrainState:
    params: Any
    target_params: Any
    opt_state: Any
    buffer: replay.BufferState
    env_state: Any
    obs: jax.Array
    ou: exploration.OUState
    guided: jax.Array  # bool: the current episode is played by the teacher
    episode_return: jax.Array
    key: jax.Array  # one key, or with num_envs > 1 one per table [num_envs]
    env_steps: jax.Array  # int32, env steps of every table
    updates: jax.Array  # int32
    episodes: jax.Array  # int32, finished episodes
    target: schedules.TargetSchedule
    plan: Any = None  # teacher="oracle": each table's guided fixed layout (int32), else None
    # The aimed teacher's (and aim features') contact-normal angle for each table's puck, searched
    # once per episode at its reset (float32); None where neither uses it.
    aim: Any = None


class ChunkMetrics(NamedTuple):
    """Per-chunk summaries (means over the chunk), all determined by the seed."""

    episodes: jax.Array  # finished in this chunk
    train_return: jax.Array  # mean return of the episodes finished (NaN-free: 0 if none)
    train_goal_rate: jax.Array
    loss: jax.Array
    first_bad_step: jax.Array  # env step of the first non-finite loss, -1 if none
    epsilon: jax.Array
    target_period: jax.Array
    target_copies: jax.Array


class Trainer(NamedTuple):
    """The compiled pieces of one training run (each for one seed: vmap them)."""

    config: TrainConfig
    env_params: EnvParams
    init: Any  # (key, hparams) -> TrainState
    run_chunk: Any  # (TrainState, hparams) -> (TrainState, ChunkMetrics)
    q_values: Any  # (params, obs[..., 8]) -> Q[..., 25]
    policy: Any  # (params, obs[8]) -> the greedy grid action (int)
    value: Any  # (params, obs[..., 8]) -> max_a Q
    continuous: bool = False  # the policy's actions are grid indices


def make_q_network(config: TrainConfig, env_params: EnvParams):
    """(net, q_values(params, obs[..., 8])). `net.init` takes the raw observation, or with
    features on an input of `features.feature_size(config.features)`."""
    net = QNetwork(hidden=tuple(config.hidden), num_actions=NUM_ACTIONS,
                   layer_norm=bool(config.layer_norm))
    if config.features == "raw":  # the paper's input, scaled inside the network (as always)
        scale = obs_scale(env_params)

        def q_values(params, obs):
            return net.apply(params, obs, scale)
    else:
        features = make_features(config.features, env_params, config.aim_goal_bonus)

        def q_values(params, obs):
            return net.apply(params, features(obs))

    return net, q_values


def make_optimizer():
    # RMSProp as the paper; the learning rate, decay and eps sit in the state so they vmap.
    return optax.inject_hyperparams(optax.rmsprop)(learning_rate=1e-3, decay=0.999, eps=1e-6)


def make_guide(config: TrainConfig, env: StrikeEnv, env_params: EnvParams):
    """The guided episodes' teacher: (guide(env_state, plan, aim=None) -> grid action, plans or
    None); `aim` is the episode's aim where the trainer carries one (None: searched here).

    "paper": the Section 4.5 teacher (head for the puck at top speed). "aimed": the aimed
    teacher of `gdqn_jax.env.aimed` (comes round onto the puck-goal line at full diagonal speed).
    "oracle": the shipped oracle plans of the preset's fixed layouts, replayed open loop; a guided
    episode then starts on one of those layouts (`plan` is its index)."""
    if config.teacher == "paper":
        return (lambda state, plan, aim=None: env.teacher_action(state, env_params)), None
    if config.teacher == "aimed":
        bonus = float(config.aim_goal_bonus)
        return (lambda state, plan, aim=None: aimed.aimed_teacher_action(
            state, env_params, bonus, aim)), None
    table = shipped_oracle_plans(config.preset)
    horizon = int(env_params.max_steps_in_episode)
    actions = np.full((len(FIXED_NAMES), horizon), NO_OP, np.int32)
    for i, name in enumerate(FIXED_NAMES):
        plan = table[name]["actions"][:horizon]
        actions[i, :len(plan)] = plan
    actions = jnp.asarray(actions)
    xy = jnp.asarray([table[n]["puck_xy"] for n in FIXED_NAMES], jnp.float32)

    def guide(state, plan, aim=None):
        t = jnp.minimum(state.time, horizon - 1)
        return actions[jnp.maximum(plan, 0), t]

    return guide, xy


class Table(NamedTuple):
    """What each table carries between steps (a leading [num_envs] axis when num_envs > 1)."""

    env_state: Any
    obs: jax.Array
    ou: exploration.OUState
    guided: jax.Array
    episode_return: jax.Array
    plan: Any  # int32: the fixed layout of an oracle-guided episode (teacher="oracle"), or None
    aim: Any  # float32: the episode's aim (TrainState.aim), or None


def make_train(config: TrainConfig, env: StrikeEnv, env_params: EnvParams) -> Trainer:
    config = config.validate()
    net, q_values = make_q_network(config, env_params)
    # With features on, the buffer stores each observation's features, computed once as the
    # step is taken, and the updates feed them to the network as they are: the aim features
    # cost a search over contact angles per observation, too much to redo for every minibatch.
    # The aim (the aimed teacher's contact normal, a function of the puck at rest alone) is
    # searched once per episode, at its reset, and carried in the table's state: the steps of
    # the episode and its stored transitions reuse it instead of searching at every step.
    uses_aim = config.features in ("aim", "advice") or config.teacher == "aimed"
    if config.features == "raw":
        store, q_stored = (lambda obs, aim: obs), q_values
    else:
        features = make_features(config.features, env_params, config.aim_goal_bonus)
        if config.features in ("aim", "advice"):
            store = features
        else:
            store = lambda obs, aim: features(obs)
        q_stored = net.apply
    if uses_aim:
        def search_aim(env_state):
            return aimed.aim(env_state.puck_pos, env_params, config.aim_goal_bonus)
    buffer = replay.make_replay(config.buffer_size, config.batch_size)
    optimizer = make_optimizer()
    grid = env.action_grid(env_params)
    guide, guide_xy = make_guide(config, env, env_params)
    # features="advice" one-hot the aimed teacher's action in the observed state, with the same
    # goal bonus; the observation holds the state exactly, so the guide's action is read off it.
    advice_is_guide = config.features == "advice" and config.teacher == "aimed"
    # One table runs unbatched (the one-table program, bit for bit); more run under one vmap.
    num_envs, n_step = config.num_envs, config.n_step

    def greedy_action(params, obs):
        return jnp.argmax(q_values(params, obs)).astype(jnp.int32)

    def value(params, obs):
        return jnp.max(q_values(params, obs), axis=-1)

    def start_guided(key, obs, env_state, guided):
        """With teacher="oracle" a guided episode starts on one of the fixed layouts."""
        if guide_xy is None:
            return obs, env_state, None
        plan = jax.random.randint(jax.random.fold_in(key, 1), (), 0, guide_xy.shape[0])
        g_obs, g_state = env.reset_at(env_params, guide_xy[plan])
        env_state = jax.tree.map(lambda a, b: jnp.where(guided, a, b), g_state, env_state)
        return jnp.where(guided, g_obs, obs), env_state, jnp.where(guided, plan, -1)

    def init_table(env_key, guide_key, hp):
        obs, env_state = env.reset(env_key, env_params)
        guided = jax.random.bernoulli(guide_key, hp.eps_p)
        obs, env_state, plan = start_guided(guide_key, obs, env_state, guided)
        aim = search_aim(env_state) if uses_aim else None
        return Table(env_state, obs, exploration.ou_init(2), guided, jnp.float32(0), plan, aim)

    def init(key, hp: HParams) -> TrainState:
        key, net_key, env_key = jax.random.split(key, 3)
        params = net.init(net_key, store(jnp.zeros(OBS_SIZE, jnp.float32), jnp.float32(0)))
        opt_state = optimizer.init(params)
        opt_state = _set_opt_hparams(opt_state, hp)
        key, guide_key = jax.random.split(key)
        if num_envs == 1:
            tab = init_table(env_key, guide_key, hp)
        else:
            env_keys = jax.random.split(env_key, num_envs)
            guide_keys = jax.random.split(guide_key, num_envs)
            tab = jax.vmap(init_table, in_axes=(0, 0, None))(env_keys, guide_keys, hp)
            key = jax.random.split(key, num_envs)  # each table draws from its own key
        one_obs = tab.obs if num_envs == 1 else tab.obs[0]
        one_obs = store(one_obs, jnp.float32(0))  # the row's shape only
        example = replay.Transition(
            obs=one_obs, action=jnp.int32(0), reward=jnp.float32(0), next_obs=one_obs,
            terminated=jnp.bool_(False), done=jnp.bool_(False) if n_step > 1 else None,
            guided=jnp.bool_(False) if config.imitation else None,
            teacher=jnp.int32(0) if config.imitation == 2 else None,
        )
        return TrainState(
            params=params,
            target_params=params,
            opt_state=opt_state,
            buffer=buffer.init(example),
            env_state=tab.env_state,
            obs=tab.obs,
            ou=tab.ou,
            guided=tab.guided,
            episode_return=tab.episode_return,
            key=key,
            env_steps=jnp.int32(0),
            updates=jnp.int32(0),
            episodes=jnp.int32(0),
            target=schedules.target_init(hp.target_first),
            plan=tab.plan,
            aim=tab.aim,
        )

    def act(tab: Table, x, params, hp: HParams, epsilon, key, scale):
        """The behaviour policy of Algorithm 1 for one table and step: (action, new OU state,
        the teacher's action). `x` is `store(tab.obs)`, the network's input (computed once for
        acting and storing); `scale` (None for one table) multiplies this table's epsilon and OU
        sigma."""
        ou_key, eps_key = jax.random.split(key)
        sigma = hp.ou_sigma if scale is None else hp.ou_sigma * scale
        epsilon = epsilon if scale is None else epsilon * scale
        ou = exploration.ou_step(tab.ou, ou_key, hp.ou_theta, sigma, hp.ou_dt,
                                 repel=hp.ou_repel > 0.5)
        q = q_stored(params, x)
        greedy = jnp.argmax(q)
        noisy = env.project(grid[greedy] + ou.x, env_params)
        explore = exploration.epsilon_greedy(eps_key, q, epsilon)
        # epsilon_greedy returns argmax when it does not explore: swap in the noisy greedy one.
        behaviour = jnp.where(explore == greedy, noisy, explore)
        if advice_is_guide:  # the advice features hold this very action: no second search
            teacher = jnp.argmax(x[-NUM_ACTIONS:])
        else:
            teacher = guide(tab.env_state, tab.plan, tab.aim)
        action = jnp.where(tab.guided, teacher, behaviour).astype(jnp.int32)
        return action, ou, teacher.astype(jnp.int32)

    def table_step(tab: Table, params, hp: HParams, epsilon, act_key, reset_key, guide_key,
                   scale=None):
        """Act, step the table (auto-reset), and start the next episode where one ended."""
        x = store(tab.obs, tab.aim)
        action, ou, teacher = act(tab, x, params, hp, epsilon, act_key, scale)
        obs, env_state, reward, terminated, truncated, info = step_autoreset(
            env, reset_key, tab.env_state, action, env_params
        )
        done = terminated | truncated
        transition = replay.Transition(
            # final_obs is still this episode's: its aim. (After a strike the puck has moved,
            # but a terminal next state is never bootstrapped from.)
            obs=x, action=action, reward=reward, next_obs=store(info["final_obs"], tab.aim),
            terminated=terminated, done=done if n_step > 1 else None,
            guided=tab.guided if config.imitation else None,
            teacher=teacher if config.imitation == 2 else None,
        )
        episode_return = tab.episode_return + reward
        new_guided = jax.random.bernoulli(guide_key, hp.eps_p)
        guided = jnp.where(done, new_guided, tab.guided)
        plan = tab.plan
        if guide_xy is not None:
            s_obs, s_state, s_plan = start_guided(guide_key, obs, env_state, done & new_guided)
            obs, env_state = s_obs, s_state
            plan = jnp.where(done, s_plan, plan)
        new_tab = Table(
            env_state=env_state,
            obs=obs,
            ou=jax.tree.map(lambda x: jnp.where(done, 0.0, x), ou),
            guided=guided,
            episode_return=jnp.where(done, 0.0, episode_return),
            plan=plan,
            aim=tab.aim,  # the next episode's, where one started: step() searches it
        )
        out = dict(done=done, ret=episode_return, goal=info["goal"])
        return new_tab, transition, out

    def loss_fn(params, target_params, batch, discount, hp):
        q_tm1 = q_stored(params, batch.obs)
        q_t_online = q_stored(params, batch.next_obs)
        q_t_target = q_stored(target_params, batch.next_obs)
        discount_t = discount * (1.0 - batch.terminated.astype(jnp.float32))
        huber = float(config.huber_delta) or None
        per_example = jax.vmap(lambda *a: losses.double_q_loss(*a, huber_delta=huber))(
            q_tm1, batch.action, batch.reward, discount_t, q_t_target, q_t_online
        )
        loss = jnp.mean(per_example)
        if config.imitation:  # the teacher's action must beat the others by a margin: on its
            # own (guided) steps, whose action it was, or (2) on every step, by its stored label
            if config.imitation == 1:
                label, demo = batch.action, batch.guided.astype(jnp.float32)
            else:
                label, demo = batch.teacher, jnp.ones_like(batch.reward)
            margin = jax.vmap(losses.large_margin_loss, in_axes=(0, 0, None))(
                q_tm1, label, hp.demo_margin)
            loss = loss + hp.demo_weight * jnp.sum(demo * margin) / jnp.maximum(jnp.sum(demo), 1)
        return loss

    def n_step_batch(buf, key, discount):
        """A minibatch of n-step targets' inputs: the window's first transition with its reward
        replaced by the n-step return, the bootstrap obs, and a discount that already holds
        gamma^m (1 - terminated); `terminated` is then False so loss_fn keeps that discount."""
        win = buffer.sample_windows(buf, key, n_step, num_envs)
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
        return batch, disc

    def update(params, target_params, opt_state, buf, hp: HParams, key):
        if n_step == 1:
            batch, discount = buffer.sample(buf, key), hp.discount
        else:
            batch, discount = n_step_batch(buf, key, hp.discount)
        loss, grads = jax.value_and_grad(loss_fn)(params, target_params, batch, discount, hp)
        updates, opt_state = optimizer.update(grads, opt_state, params)
        params = optax.apply_updates(params, updates)
        return params, opt_state, loss

    def learn(ts: TrainState, buf, hp: HParams, key, episodes):
        """updates_per_step gradient steps, each followed by the target schedule's check."""

        def one(carry, k):
            params, opt_state, target_params, target, n_updates = carry
            params, opt_state, loss = update(params, target_params, opt_state, buf, hp, k)
            n_updates = n_updates + 1
            counter = n_updates if config.target_unit == "updates" else episodes
            target, do_copy = schedules.target_update(
                target, counter, hp.target_growth, hp.target_grow_every
            )
            target_params = jax.lax.cond(do_copy, lambda: params, lambda: target_params)
            return (params, opt_state, target_params, target, n_updates), loss

        # lr_end = 1 gives a factor of exactly 1.0, so the paper's updates keep their bits.
        frac = jnp.minimum(ts.env_steps.astype(jnp.float32) / config.total_steps, 1.0)
        hyper = dict(ts.opt_state.hyperparams)
        hyper["learning_rate"] = jnp.asarray(hp.learning_rate * (1.0 + (hp.lr_end - 1.0) * frac),
                                             jnp.float32)
        opt_state = ts.opt_state._replace(hyperparams=hyper)
        carry = (ts.params, opt_state, ts.target_params, ts.target, ts.updates)
        if config.updates_per_step == 1:
            carry, loss = one(carry, key)
        else:
            carry, loss = jax.lax.scan(one, carry, jax.random.split(key, config.updates_per_step))
            loss = jnp.mean(loss)
        return carry, loss

    def step(ts: TrainState, hp: HParams):
        epsilon = schedules.linear_epsilon(
            ts.env_steps, hp.epsilon_start, hp.epsilon_end, hp.epsilon_warmup
        )
        tab = Table(ts.env_state, ts.obs, ts.ou, ts.guided, ts.episode_return, ts.plan, ts.aim)
        if num_envs == 1:
            key, act_key, sample_key, reset_key, guide_key = jax.random.split(ts.key, 5)
            tab, transition, out = table_step(tab, ts.params, hp, epsilon, act_key, reset_key,
                                              guide_key)
            buf = buffer.add(ts.buffer, transition)
        else:
            keys = jax.vmap(lambda k: jax.random.split(k, 5))(ts.key)
            key, sample_key = keys[:, 0], keys[0, 2]  # the learner draws from table 0's key
            rank = jnp.arange(num_envs, dtype=jnp.float32) / (num_envs - 1)
            scale = jnp.exp(-hp.explore_spread * rank)
            tab, transition, out = jax.vmap(
                table_step, in_axes=(0, None, None, None, 0, 0, 0, 0)
            )(tab, ts.params, hp, epsilon, keys[:, 1], keys[:, 3], keys[:, 4], scale)
            buf = buffer.add_batch(ts.buffer, transition)
        if uses_aim:
            tab = tab._replace(aim=new_aims(tab, out["done"]))
        env_steps = ts.env_steps + num_envs
        episodes = ts.episodes + jnp.sum(out["done"]).astype(jnp.int32)

        # Gradient steps once the buffer holds learning_starts transitions. A cond: one seed's
        # program (the runner does not vmap a batch of one) skips the update and the copies a
        # select would make of the parameters and optimiser state at every step; under vmap it
        # becomes that select, with the same bits (tests/reference/one_table.py's test runs both).
        learning = env_steps >= config.learning_starts
        if config.learning_starts_episodes:
            learning = learning & (episodes >= config.learning_starts_episodes)
        old = (ts.params, ts.opt_state, ts.target_params, ts.target, ts.updates)
        (params, opt_state, target_params, target, updates), loss = jax.lax.cond(
            learning, lambda: learn(ts, buf, hp, sample_key, episodes),
            lambda: (old, jnp.float32(0.0)))
        ts = ts.replace(
            params=params,
            target_params=target_params,
            opt_state=opt_state,
            buffer=buf,
            env_state=tab.env_state,
            obs=tab.obs,
            ou=tab.ou,
            guided=tab.guided,
            episode_return=tab.episode_return,
            plan=tab.plan,
            aim=tab.aim,
            key=key,
            env_steps=env_steps,
            updates=updates,
            episodes=episodes,
            target=target,
        )
        out = dict(
            **out,
            loss=jnp.where(learning, loss, 0.0),
            learning=learning,
            bad=learning & ~jnp.isfinite(loss),
            step=env_steps,
            epsilon=epsilon,
        )
        return ts, out

    def new_aims(tab: Table, done):
        """The aim of each table that starts a new episode; the search runs only at a step where
        some table's episode ended (a cond over all the tables: under an outer vmap over seeds
        it becomes a select, which searches at every step, once)."""
        search = search_aim if num_envs == 1 else jax.vmap(search_aim)
        return jax.lax.cond(jnp.any(done),
                            lambda: jnp.where(done, search(tab.env_state), tab.aim),
                            lambda: tab.aim)

    def run_chunk(ts: TrainState, hp: HParams):
        ts, out = jax.lax.scan(lambda c, _: step(c, hp), ts, None, length=config.scan_steps)
        metrics = ChunkMetrics(
            **summarize_chunk(out),
            epsilon=out["epsilon"][-1],
            target_period=ts.target.period,
            target_copies=ts.target.copies,
        )
        return ts, metrics

    return Trainer(
        config=config,
        env_params=env_params,
        init=init,
        run_chunk=run_chunk,
        q_values=q_values,
        policy=greedy_action,
        value=value,
    )


def tree_select(pred, on_true, on_false):
    """`on_true` where `pred`, else `on_false`, leaf by leaf (both trees already computed)."""
    return jax.tree.map(lambda a, b: jnp.where(pred, a, b), on_true, on_false)


def summarize_chunk(out: dict) -> dict:
    """The algorithm-independent ChunkMetrics fields from a chunk's stacked per-step outputs
    (done, ret, goal, loss, learning, bad, step): means over the episodes finished and the
    updates made, with non-finite losses left out and the env step of the first one recorded."""
    n_done = jnp.sum(out["done"])
    n_learn = jnp.maximum(jnp.sum(out["learning"]), 1)
    first_bad = jnp.where(jnp.any(out["bad"]), out["step"][jnp.argmax(out["bad"])], -1)
    return dict(
        episodes=n_done,
        train_return=jnp.sum(jnp.where(out["done"], out["ret"], 0.0)) / jnp.maximum(n_done, 1),
        train_goal_rate=jnp.sum(out["done"] & out["goal"]) / jnp.maximum(n_done, 1),
        loss=jnp.sum(jnp.where(out["bad"], 0.0, out["loss"])) / n_learn,
        first_bad_step=first_bad.astype(jnp.int32),
    )


def _set_opt_hparams(opt_state, hp: HParams):
    """Write the traced RMSProp settings into the inject_hyperparams state."""
    hyper = dict(opt_state.hyperparams)
    hyper["learning_rate"] = jnp.asarray(hp.learning_rate, jnp.float32)
    hyper["decay"] = jnp.asarray(hp.rms_decay, jnp.float32)
    hyper["eps"] = jnp.asarray(hp.rms_eps, jnp.float32)
    return opt_state._replace(hyperparams=hyper)


def whole_run(trainer: Trainer):
    """`run(key, hparams) -> (TrainState, ChunkMetrics per chunk)`: a trainer's whole run as one
    pure function (chunks under an outer scan), for one seed's hparams (vmap for many)."""

    def run(key, hp):
        chex.assert_rank(jax.tree.leaves(hp), 0)
        ts = trainer.init(key, hp)
        return jax.lax.scan(lambda c, _: trainer.run_chunk(c, hp), ts, None,
                            length=trainer.config.num_chunks)

    return run


def train(config: TrainConfig, env: StrikeEnv, env_params: EnvParams):
    """`train(key, hparams) -> (TrainState, ChunkMetrics per chunk)`: the whole run as one pure
    function, for users who vmap or jit it themselves. Under `jax.shard_map` over a vmapped
    batch, pass `check_vma=False` (each shard runs alone): this JAX's varying-axes check refuses
    the batching of the learning gate's `lax.cond` (the bench's sharded layout does so)."""
    return whole_run(make_train(config, env, env_params))
