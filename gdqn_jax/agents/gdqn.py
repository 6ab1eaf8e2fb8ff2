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
from gdqn_jax.agents.hyper import build_hparams, checker
from gdqn_jax.agents.networks import QNetwork
from gdqn_jax.env import EnvParams, StrikeEnv, step_autoreset
from gdqn_jax.env.params import NUM_ACTIONS, OBS_SIZE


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
    num_eval_layouts: int = 256
    eval_seed: int = 2024  # the fixed evaluation layouts are the same for every seed
    env_overrides: tuple[tuple[str, float], ...] = ()

    def validate(self) -> TrainConfig:
        def need(cond, name, what):
            if not cond:
                raise ValueError(f"TrainConfig.{name} = {getattr(self, name)!r}: {what}")

        need(self.algo in ("gdqn", "ddqn", "ddpg"), "algo", "choose 'gdqn', 'ddqn' or 'ddpg'")
        for name in ("total_steps", "chunk_steps", "buffer_size", "batch_size",
                     "num_eval_layouts"):
            value = getattr(self, name)
            need(isinstance(value, int) and value > 0, name, "must be a positive integer")
        need(self.total_steps % self.chunk_steps == 0, "total_steps",
             f"must be a multiple of chunk_steps ({self.chunk_steps})")
        need(self.batch_size <= self.buffer_size, "batch_size", "larger than the buffer")
        need(isinstance(self.learning_starts, int) and self.learning_starts >= self.batch_size,
             "learning_starts", f"must be an integer >= batch_size ({self.batch_size})")
        need(self.target_unit in ("updates", "episodes"), "target_unit",
             "choose 'updates' or 'episodes'")
        need(len(self.hidden) > 0 and all(int(h) > 0 for h in self.hidden), "hidden",
             "hidden sizes must be positive")
        return self

    @property
    def num_chunks(self) -> int:
        return self.total_steps // self.chunk_steps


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
    target_first: jax.Array  # the first target period C_0 (in target_unit)
    target_growth: jax.Array  # C_r; 1 gives the fixed period of DQN
    target_grow_every: jax.Array  # grow C only at every k-th copy (the authors' code: 2)
    rms_decay: jax.Array
    rms_eps: jax.Array


# Defaults. discount 0.99 rather than the authors' 0.999: with 150-step episodes and a strike
# worth ~500 against a time penalty of 0.5 a step, 0.99 keeps Q-targets within a few hundred and
# learned markedly faster in our runs, while still valuing a strike 50 steps away at 0.6 of its
# worth, so striking early still pays (the README records the comparison).
HPARAM_DEFAULTS: dict[str, dict[str, float]] = {
    "gdqn": dict(
        learning_rate=2.5e-4, discount=0.99, epsilon_start=1.0, epsilon_end=0.1,
        epsilon_warmup=10_000, eps_p=0.1, ou_theta=0.5, ou_sigma=5.0, ou_dt=0.05,
        target_first=200, target_growth=1.2, target_grow_every=1, rms_decay=0.999,
        rms_eps=1e-6,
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
    need("target_first", lambda v: v >= 1, "must be at least 1")
    need("target_growth", lambda v: v >= 1, "C_r must be >= 1")
    need("target_grow_every", lambda v: (v >= 1) & (v == np.round(v)), "a positive integer")
    need("rms_decay", lambda v: (v > 0) & (v < 1), "must lie in (0, 1)")
    need("rms_eps", lambda v: v > 0, "must be positive")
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
    key: jax.Array
    env_steps: jax.Array  # int32
    updates: jax.Array  # int32
    episodes: jax.Array  # int32, finished episodes
    target: schedules.TargetSchedule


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


def obs_scale(env_params: EnvParams) -> jax.Array:
    """Input scaling of the Q-network: positions by the half-length of the table, velocities by
    twice the mallet's top speed (a struck puck moves up to ~2.8 times faster)."""
    pos = env_params.x_max
    vel = 2.0 * env_params.max_speed
    return jnp.stack([pos, vel, pos, vel, pos, vel, pos, vel]).astype(jnp.float32)


def make_q_network(config: TrainConfig, env_params: EnvParams):
    net = QNetwork(hidden=tuple(config.hidden), num_actions=NUM_ACTIONS)
    scale = obs_scale(env_params)

    def q_values(params, obs):
        return net.apply(params, obs, scale)

    return net, q_values


def make_optimizer():
    # RMSProp as the paper; the learning rate, decay and eps sit in the state so they vmap.
    return optax.inject_hyperparams(optax.rmsprop)(learning_rate=1e-3, decay=0.999, eps=1e-6)


def make_train(config: TrainConfig, env: StrikeEnv, env_params: EnvParams) -> Trainer:
    config = config.validate()
    net, q_values = make_q_network(config, env_params)
    buffer = replay.make_replay(config.buffer_size, config.batch_size)
    optimizer = make_optimizer()
    grid = env.action_grid(env_params)

    def greedy_action(params, obs):
        return jnp.argmax(q_values(params, obs)).astype(jnp.int32)

    def value(params, obs):
        return jnp.max(q_values(params, obs), axis=-1)

    def init(key, hp: HParams) -> TrainState:
        key, net_key, env_key = jax.random.split(key, 3)
        params = net.init(net_key, jnp.zeros(OBS_SIZE, jnp.float32))
        opt_state = optimizer.init(params)
        opt_state = _set_opt_hparams(opt_state, hp)
        obs, env_state = env.reset(env_key, env_params)
        example = replay.Transition(
            obs=obs, action=jnp.int32(0), reward=jnp.float32(0), next_obs=obs,
            terminated=jnp.bool_(False),
        )
        key, guide_key = jax.random.split(key)
        return TrainState(
            params=params,
            target_params=params,
            opt_state=opt_state,
            buffer=buffer.init(example),
            env_state=env_state,
            obs=obs,
            ou=exploration.ou_init(2),
            guided=jax.random.bernoulli(guide_key, hp.eps_p),
            episode_return=jnp.float32(0),
            key=key,
            env_steps=jnp.int32(0),
            updates=jnp.int32(0),
            episodes=jnp.int32(0),
            target=schedules.target_init(hp.target_first),
        )

    def act(ts: TrainState, hp: HParams, key):
        """The behaviour policy of Algorithm 1 for one step; returns (action, new OU state)."""
        ou_key, eps_key = jax.random.split(key)
        ou = exploration.ou_step(ts.ou, ou_key, hp.ou_theta, hp.ou_sigma, hp.ou_dt)
        q = q_values(ts.params, ts.obs)
        greedy = jnp.argmax(q)
        noisy = env.project(grid[greedy] + ou.x, env_params)
        epsilon = schedules.linear_epsilon(
            ts.env_steps, hp.epsilon_start, hp.epsilon_end, hp.epsilon_warmup
        )
        explore = exploration.epsilon_greedy(eps_key, q, epsilon)
        # epsilon_greedy returns argmax when it does not explore: swap in the noisy greedy one.
        behaviour = jnp.where(explore == greedy, noisy, explore)
        teacher = env.teacher_action(ts.env_state, env_params)
        action = jnp.where(ts.guided, teacher, behaviour).astype(jnp.int32)
        return action, ou, epsilon

    def loss_fn(params, target_params, batch, discount):
        q_tm1 = q_values(params, batch.obs)
        q_t_online = q_values(params, batch.next_obs)
        q_t_target = q_values(target_params, batch.next_obs)
        discount_t = discount * (1.0 - batch.terminated.astype(jnp.float32))
        per_example = jax.vmap(losses.double_q_loss)(
            q_tm1, batch.action, batch.reward, discount_t, q_t_target, q_t_online
        )
        return jnp.mean(per_example)

    def update(ts: TrainState, hp: HParams, key):
        batch = buffer.sample(ts.buffer, key)
        loss, grads = jax.value_and_grad(loss_fn)(
            ts.params, ts.target_params, batch, hp.discount
        )
        updates, opt_state = optimizer.update(grads, ts.opt_state, ts.params)
        params = optax.apply_updates(ts.params, updates)
        return params, opt_state, loss

    def step(ts: TrainState, hp: HParams):
        key, act_key, sample_key, reset_key, guide_key = jax.random.split(ts.key, 5)
        action, ou, epsilon = act(ts, hp, act_key)
        obs, env_state, reward, terminated, truncated, info = step_autoreset(
            env, reset_key, ts.env_state, action, env_params
        )
        transition = replay.Transition(
            obs=ts.obs, action=action, reward=reward, next_obs=info["final_obs"],
            terminated=terminated,
        )
        buf = buffer.add(ts.buffer, transition)
        env_steps = ts.env_steps + 1

        # One gradient step per env step once the buffer holds learning_starts transitions.
        # A select rather than a cond: under vmap a cond would run both branches anyway.
        learning = env_steps >= config.learning_starts
        new_params, new_opt, loss = update(ts.replace(buffer=buf), hp, sample_key)
        params = tree_select(learning, new_params, ts.params)
        opt_state = tree_select(learning, new_opt, ts.opt_state)
        updates = ts.updates + learning.astype(jnp.int32)

        done = terminated | truncated
        episodes = ts.episodes + done.astype(jnp.int32)
        counter = updates if config.target_unit == "updates" else episodes
        target, do_copy = schedules.target_update(
            ts.target, counter, hp.target_growth, hp.target_grow_every
        )
        do_copy = do_copy & learning
        target = tree_select(learning, target, ts.target)
        target_params = tree_select(do_copy, params, ts.target_params)

        episode_return = ts.episode_return + reward
        new_guided = jax.random.bernoulli(guide_key, hp.eps_p)
        ts = ts.replace(
            params=params,
            target_params=target_params,
            opt_state=opt_state,
            buffer=buf,
            env_state=env_state,
            obs=obs,
            ou=jax.tree.map(lambda x: jnp.where(done, 0.0, x), ou),
            guided=jnp.where(done, new_guided, ts.guided),
            episode_return=jnp.where(done, 0.0, episode_return),
            key=key,
            env_steps=env_steps,
            updates=updates,
            episodes=episodes,
            target=target,
        )
        out = dict(
            done=done,
            ret=episode_return,
            goal=info["goal"],
            loss=jnp.where(learning, loss, 0.0),
            learning=learning,
            bad=learning & ~jnp.isfinite(loss),
            step=env_steps,
            epsilon=epsilon,
        )
        return ts, out

    def run_chunk(ts: TrainState, hp: HParams):
        ts, out = jax.lax.scan(lambda c, _: step(c, hp), ts, None, length=config.chunk_steps)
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
    function, for users who vmap or jit it themselves."""
    return whole_run(make_train(config, env, env_params))
