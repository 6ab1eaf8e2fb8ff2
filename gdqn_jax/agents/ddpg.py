"""DDPG (Lillicrap et al. 2016), the paper's continuous-action baseline, in the style of gdqn.py:
a ladder of top-level pure functions, each taking the static `Components` first (`init`,
`update`, `train_step`, `run_chunk`), bound to the run's components by `make_train`.

The same loop as GDQN (one env step, then one gradient step, in one `lax.scan` per chunk), the
same replay buffer (with a float [2] action), the same static `TrainConfig` and the same
`Trainer` bundle (`gdqn_jax.agents.common`), so the runner's checkpoints, metrics and
evaluation serve it unchanged.

Acting: a_t = clip(mu(s_t) + n_t, -a_max, a_max) with n_t an Ornstein-Uhlenbeck process on the
acceleration, reset each episode. The env takes the continuous acceleration as it is (clipped
per axis to its limits, never projected onto the 5x5 grid).

Update, for a minibatch of transitions (s, a, r, s', terminated):

    y      = r + gamma (1 - terminated) Q'(s', mu'(s'))          (target actor and critic)
    L_Q    = mean 0.5 (y - Q(s, a))^2                            (critic step, Adam)
    L_mu   = mean -Q(s, mu(s))                                   (actor step through the new critic)
    theta' <- tau theta + (1 - tau) theta'                       (soft target updates, both nets)

A time-limit cut bootstraps (the discount is gamma (1 - terminated)).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax
from flax import struct

from gdqn_jax.agents import exploration, losses, replay
from gdqn_jax.agents.common import (
    ChunkMetrics,
    TrainConfig,
    Trainer,
    summarize_chunk,
    tree_select,
    whole_run,
)
from gdqn_jax.agents.features import obs_scale
from gdqn_jax.agents.hyper import build_hparams, checker
from gdqn_jax.agents.networks import Actor, Critic
from gdqn_jax.env import EnvParams, StrikeEnv, step_autoreset
from gdqn_jax.env.params import OBS_SIZE

ACTION_DIM = 2


@struct.dataclass
class HParams:
    """Traced hyper-parameters of DDPG: a sweep is a vmap over a batch of these."""

    actor_lr: jax.Array
    critic_lr: jax.Array
    discount: jax.Array
    tau: jax.Array  # soft target update rate, per gradient step
    ou_theta: jax.Array
    ou_sigma: jax.Array  # in acceleration units (0 switches exploration off)
    ou_dt: jax.Array
    adam_eps: jax.Array


# Lillicrap et al.'s learning rates (1e-4 actor, 1e-3 critic). tau 0.005 rather than their 0.001:
# our runs are ~1e5 updates, and a 200-update time constant lets the targets follow within a run
# (TD3's choice). The OU process is GDQN's (theta 0.5, sigma 5, dt 0.05: a stationary std of ~5,
# half the acceleration limit), so both algorithms explore with the same local noise. discount as
# GDQN's default (see gdqn.HPARAM_DEFAULTS).
HPARAM_DEFAULTS: dict[str, dict[str, float]] = {
    "ddpg": dict(actor_lr=1e-4, critic_lr=1e-3, discount=0.99, tau=0.005, ou_theta=0.5,
                 ou_sigma=5.0, ou_dt=0.05, adam_eps=1e-8),
}
HPARAM_NAMES = tuple(f.name for f in dataclasses.fields(HParams))


def make_hparams(algo: str = "ddpg", **overrides: Any) -> HParams:
    """Defaults for `algo` with overrides, validated on the host (ValueError naming the field)."""
    hp = build_hparams(HParams, HPARAM_DEFAULTS, HPARAM_NAMES, algo, overrides)
    return validate_hparams(hp)


def validate_hparams(hp: HParams) -> HParams:
    need = checker(hp)

    need("actor_lr", lambda v: v > 0, "must be positive")
    need("critic_lr", lambda v: v > 0, "must be positive")
    need("discount", lambda v: (v >= 0) & (v <= 1), "must lie in [0, 1]")
    need("tau", lambda v: (v > 0) & (v <= 1), "must lie in (0, 1]")
    need("ou_theta", lambda v: v > 0, "must be positive")
    need("ou_sigma", lambda v: v >= 0, "must be non-negative")
    need("ou_dt", lambda v: v > 0, "must be positive")
    need("ou_theta", lambda v: v * np.asarray(hp.ou_dt) < 2,
         "theta * dt must be below 2 for a stable OU process")
    need("adam_eps", lambda v: v > 0, "must be positive")
    return hp


@struct.dataclass
class TrainState:
    params: Any  # {"actor": ..., "critic": ...}
    target_params: Any  # the same structure, soft-updated
    opt_state: Any  # {"actor": ..., "critic": ...}
    buffer: replay.BufferState
    env_state: Any
    obs: jax.Array
    ou: exploration.OUState
    episode_return: jax.Array
    key: jax.Array
    env_steps: jax.Array  # int32
    updates: jax.Array  # int32
    episodes: jax.Array  # int32, finished episodes

    policy_params = property(lambda self: self.params)  # what the run evaluates and ships


def soft_update(target, online, tau):
    """theta' <- tau theta + (1 - tau) theta', leaf by leaf (tau may be traced)."""
    return jax.tree.map(lambda t, o: tau * o + (1.0 - tau) * t, target, online)


def make_optimizer():
    # Adam with the learning rate and eps in the state (inject_hyperparams), so they vmap.
    return optax.inject_hyperparams(optax.adam)(learning_rate=1e-3, eps=1e-8)


def _set_opt_hparams(opt_state, learning_rate, eps):
    hyper = dict(opt_state.hyperparams)
    hyper["learning_rate"] = jnp.asarray(learning_rate, jnp.float32)
    hyper["eps"] = jnp.asarray(eps, jnp.float32)
    return opt_state._replace(hyperparams=hyper)


def make_networks(config: TrainConfig, env_params: EnvParams):
    """(actor, critic, mu(params, obs) -> accel [..., 2], q(params, obs, accel) -> [...]).

    Both take the Q-network's hidden sizes and input scaling; the critic sees the action divided
    by the acceleration limit, so its inputs are all of order one."""
    actor = Actor(hidden=tuple(config.network.hidden), action_dim=ACTION_DIM)
    critic = Critic(hidden=tuple(config.network.hidden))
    scale = obs_scale(env_params)
    max_accel = jnp.asarray(env_params.max_accel, jnp.float32)

    def mu(actor_params, obs):
        return actor.apply(actor_params, obs, max_accel, scale)

    def q(critic_params, obs, accel):
        return critic.apply(critic_params, obs, accel / max_accel, scale)

    return actor, critic, mu, q


def make_losses(mu, q):
    """(critic_loss(critic_params, target_params, batch, discount),
    actor_loss(actor_params, critic_params, obs)) over a minibatch, both means of the per-example
    losses in `losses`. target_params = {"actor", "critic"}: y uses the target actor and critic."""

    def critic_loss(critic_params, target_params, batch, discount):
        q_tm1 = q(critic_params, batch.obs, batch.action)
        a_t = mu(target_params["actor"], batch.next_obs)
        q_t = q(target_params["critic"], batch.next_obs, a_t)
        discount_t = discount * (1.0 - batch.terminated.astype(jnp.float32))
        per_example = jax.vmap(losses.ddpg_critic_loss)(q_tm1, batch.reward, discount_t, q_t)
        return jnp.mean(per_example)

    def actor_loss(actor_params, critic_params, obs):
        q_value = q(critic_params, obs, mu(actor_params, obs))
        return jnp.mean(jax.vmap(losses.ddpg_actor_loss)(q_value))

    return critic_loss, actor_loss


class Components(NamedTuple):
    """The static pieces of a DDPG run, built once by `make_components`."""

    config: TrainConfig
    env: StrikeEnv
    env_params: EnvParams
    actor: Actor
    critic: Critic
    mu: Callable  # (actor_params, obs) -> accel [..., 2]
    q: Callable  # (critic_params, obs, accel) -> Q [...]
    critic_loss: Callable  # (critic_params, target_params, batch, discount) -> loss
    actor_loss: Callable  # (actor_params, critic_params, obs) -> loss
    buffer: replay.Replay
    optimizer: optax.GradientTransformation
    max_accel: jax.Array


def make_components(config: TrainConfig, env: StrikeEnv, env_params: EnvParams) -> Components:
    config = config.validate()
    actor, critic, mu, q = make_networks(config, env_params)
    critic_loss, actor_loss = make_losses(mu, q)
    return Components(config=config, env=env, env_params=env_params, actor=actor,
                      critic=critic, mu=mu, q=q, critic_loss=critic_loss,
                      actor_loss=actor_loss,
                      buffer=replay.make_replay(config.replay.buffer_size,
                                                config.replay.batch_size),
                      optimizer=make_optimizer(),
                      max_accel=jnp.asarray(env_params.max_accel, jnp.float32))


def policy(c: Components, params, obs):
    """The greedy (noise-free) acceleration mu(s), float32 [..., 2] within the limits."""
    return c.mu(params["actor"], obs)


def value(c: Components, params, obs):
    """Q(s, mu(s)) [...], the DDPG counterpart of max_a Q."""
    return c.q(params["critic"], obs, c.mu(params["actor"], obs))


def init(c: Components, key, hp: HParams) -> TrainState:
    key, actor_key, critic_key, env_key = jax.random.split(key, 4)
    zeros_obs = jnp.zeros(OBS_SIZE, jnp.float32)
    zeros_act = jnp.zeros(ACTION_DIM, jnp.float32)
    scale = obs_scale(c.env_params)
    params = {
        "actor": c.actor.init(actor_key, zeros_obs, c.max_accel, scale),
        "critic": c.critic.init(critic_key, zeros_obs, zeros_act, scale),
    }
    opt_state = {
        "actor": _set_opt_hparams(c.optimizer.init(params["actor"]), hp.actor_lr, hp.adam_eps),
        "critic": _set_opt_hparams(c.optimizer.init(params["critic"]), hp.critic_lr,
                                   hp.adam_eps),
    }
    obs, env_state = c.env.reset(env_key, c.env_params)
    example = replay.Transition(obs=obs, action=zeros_act, reward=jnp.float32(0), next_obs=obs,
                                terminated=jnp.bool_(False))
    return TrainState(params=params, target_params=params, opt_state=opt_state,
                      buffer=c.buffer.init(example), env_state=env_state, obs=obs,
                      ou=exploration.ou_init(ACTION_DIM), episode_return=jnp.float32(0),
                      key=key, env_steps=jnp.int32(0), updates=jnp.int32(0),
                      episodes=jnp.int32(0))


def update(c: Components, ts: TrainState, hp: HParams, key):
    """One critic step, then one actor step through the new critic (Lillicrap et al.'s
    Algorithm 1 order), then the soft target updates: (params', target', opt_state', critic
    loss, actor loss)."""
    batch = c.buffer.sample(ts.buffer, key)
    critic_loss, critic_grads = jax.value_and_grad(c.critic_loss)(
        ts.params["critic"], ts.target_params, batch, hp.discount)
    upd, critic_opt = c.optimizer.update(critic_grads, ts.opt_state["critic"],
                                         ts.params["critic"])
    critic_params = optax.apply_updates(ts.params["critic"], upd)
    actor_loss, actor_grads = jax.value_and_grad(c.actor_loss)(
        ts.params["actor"], critic_params, batch.obs)
    upd, actor_opt = c.optimizer.update(actor_grads, ts.opt_state["actor"], ts.params["actor"])
    actor_params = optax.apply_updates(ts.params["actor"], upd)
    params = {"actor": actor_params, "critic": critic_params}
    opt_state = {"actor": actor_opt, "critic": critic_opt}
    target_params = soft_update(ts.target_params, params, hp.tau)
    return params, target_params, opt_state, critic_loss, actor_loss


def train_step(c: Components, ts: TrainState, hp: HParams):
    """One env step with OU noise on the actor's acceleration, its store, and one update once
    the buffer holds learning_starts transitions: (ts', per-step outputs)."""
    key, ou_key, sample_key, reset_key = jax.random.split(ts.key, 4)
    ou = exploration.ou_step(ts.ou, ou_key, hp.ou_theta, hp.ou_sigma, hp.ou_dt)
    # Clipped to the limits (what the env would do anyway), so the buffer stores the
    # acceleration that was applied; never projected onto the grid.
    accel = jnp.clip(policy(c, ts.params, ts.obs) + ou.x, -c.max_accel, c.max_accel)
    obs, env_state, reward, terminated, truncated, info = step_autoreset(
        c.env, reset_key, ts.env_state, None, c.env_params, accel=accel)
    transition = replay.Transition(obs=ts.obs, action=accel, reward=reward,
                                   next_obs=info["final_obs"], terminated=terminated)
    buf = c.buffer.add(ts.buffer, transition)
    env_steps = ts.env_steps + 1
    # A select, not a cond: the update runs at every step and is kept once learning starts.
    learning = env_steps >= c.config.loop.learning_starts
    new_params, new_target, new_opt, critic_loss, _ = update(c, ts.replace(buffer=buf), hp,
                                                             sample_key)
    done = terminated | truncated
    episode_return = ts.episode_return + reward
    ts = ts.replace(
        params=tree_select(learning, new_params, ts.params),
        target_params=tree_select(learning, new_target, ts.target_params),
        opt_state=tree_select(learning, new_opt, ts.opt_state),
        buffer=buf, env_state=env_state, obs=obs,
        ou=jax.tree.map(lambda x: jnp.where(done, 0.0, x), ou),
        episode_return=jnp.where(done, 0.0, episode_return), key=key, env_steps=env_steps,
        updates=ts.updates + learning.astype(jnp.int32),
        episodes=ts.episodes + done.astype(jnp.int32))
    out = dict(done=done, ret=episode_return, goal=info["goal"],
               loss=jnp.where(learning, critic_loss, 0.0), learning=learning,
               bad=learning & ~jnp.isfinite(critic_loss), step=env_steps)
    return ts, out


def run_chunk(c: Components, ts: TrainState, hp: HParams):
    """config.loop.chunk_steps train steps under one `lax.scan`, and their summary."""
    ts, out = jax.lax.scan(lambda s, _: train_step(c, s, hp), ts, None,
                           length=c.config.loop.chunk_steps)
    metrics = ChunkMetrics(
        **summarize_chunk(out),  # its loss is the critic's
        # No epsilon-greedy in DDPG; the target fields carry the soft update's time constant
        # 1 / tau (in updates) and the number of soft updates made.
        epsilon=jnp.float32(0.0), target_period=1.0 / hp.tau, target_copies=ts.updates)
    return ts, metrics


def make_train(config: TrainConfig, env: StrikeEnv, env_params: EnvParams) -> Trainer:
    """The trainer of `config`: the ladder's functions bound to the run's static components."""
    c = make_components(config, env, env_params)

    # Plain functions rather than partial objects, as gdqn.make_train's.
    def init_state(key, hp: HParams) -> TrainState:
        return init(c, key, hp)

    def chunk(ts: TrainState, hp: HParams):
        return run_chunk(c, ts, hp)

    def greedy(params, obs):
        return policy(c, params, obs)

    def q_value(params, obs):
        return value(c, params, obs)

    return Trainer(
        config=c.config, env_params=env_params, init=init_state, run_chunk=chunk,
        # No action grid: Q(s, mu(s)) as a one-column "Q-vector", so max over it is `value`.
        q_values=lambda params, obs: q_value(params, obs)[..., None],
        policy=greedy, value=q_value, continuous=True)


def train(config: TrainConfig, env: StrikeEnv, env_params: EnvParams):
    """`train(key, hparams) -> (TrainState, ChunkMetrics per chunk)`: the whole run as one pure
    function, for users who vmap or jit it themselves."""
    return whole_run(make_train(config, env, env_params))
