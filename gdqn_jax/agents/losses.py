"""Per-example losses (rlax style): write for one transition, `jax.vmap` at the call site.

Every function takes `discount_t` = gamma * (1 - terminated_t), computed by the caller: a true
terminal state (strike, wall) does not bootstrap, a time-limit truncation does (discount gamma).
The paper's equations carry no discount (gamma = 1); the authors' code used gamma = 0.999.

Losses are 0.5 * td^2, the paper's squared error (eq. 2) halved so that its gradient with
respect to Q(s_t, a_t) is -td. The factor is immaterial under RMSProp/Adam (scale-invariant up
to their epsilon) and halves the effective SGD step size. An optional Huber loss is offered but
is off by default, as in the paper.
"""

import chex
import jax
import jax.numpy as jnp


def _squared_or_huber(td: jax.Array, huber_delta: float | None) -> jax.Array:
    if huber_delta is None:
        return 0.5 * jnp.square(td)
    abs_td = jnp.abs(td)
    quadratic = jnp.minimum(abs_td, huber_delta)
    return 0.5 * jnp.square(quadratic) + huber_delta * (abs_td - quadratic)


def double_q_target(
    r_t: jax.Array, discount_t: jax.Array, q_t_target: jax.Array, q_t_online: jax.Array
) -> jax.Array:
    """Double-DQN target (the paper's eq. 7 with a discount):

        y = r_t + discount_t * Q(s_{t+1}, argmax_a Q(s_{t+1}, a; theta); theta^-)

    r_t, discount_t: scalars. q_t_target, q_t_online: [num_actions], the target and online
    networks at s_{t+1}. Returns a float32 scalar. No stop_gradient here; the loss applies it.
    """
    chex.assert_rank([r_t, discount_t, q_t_target, q_t_online], [0, 0, 1, 1])
    chex.assert_equal_shape([q_t_target, q_t_online])
    a_t = jnp.argmax(q_t_online)
    return r_t + discount_t * q_t_target[a_t]


def n_step_return(
    rewards: jax.Array, terminated: jax.Array, done: jax.Array, gamma: jax.Array
) -> tuple[jax.Array, jax.Array, jax.Array]:
    """The n-step return of a window of one table's consecutive transitions, cut at the first
    episode end inside it.

    rewards, terminated, done: [n] (done = terminated or truncated). With m the number of steps
    up to and including the first done (n if none):

        G = sum_{j < m} gamma^j r_j,   discount = gamma^m (1 - terminated_{m-1}),

    and the bootstrap state is next_obs of step m - 1 (returned as its index m - 1). A terminal
    inside the window stops the return and does not bootstrap; a truncation stops it and
    bootstraps from the true final observation. n = 1 gives (r_0, gamma (1 - terminated_0), 0).
    """
    chex.assert_rank([rewards, terminated, done, gamma], [1, 1, 1, 0])
    done = done.astype(jnp.float32)
    n = rewards.shape[0]
    # alive_j: no episode end among steps 0..j-1, so step j belongs to the first row's episode
    alive = jnp.concatenate([jnp.ones(1, jnp.float32), jnp.cumprod(1.0 - done)[:-1]])
    powers = gamma ** jnp.arange(n, dtype=jnp.float32)
    g = jnp.sum(alive * powers * rewards)
    m = jnp.sum(alive).astype(jnp.int32)
    last = m - 1
    discount = gamma ** m.astype(jnp.float32) * (1.0 - terminated[last].astype(jnp.float32))
    return g, discount, last


def large_margin_loss(q: jax.Array, a_e: jax.Array, margin: jax.Array) -> jax.Array:
    """The supervised loss of DQfD (Hester et al. 2018) for one demonstrated state:

        J_E = max_a [Q(s, a) + margin * (a != a_E)] - Q(s, a_E)  >= 0,

    zero exactly when the demonstrated action a_E beats every other action by at least `margin`.
    q: [num_actions]; a_e: int scalar; margin: scalar. Gradients reach q (both terms)."""
    chex.assert_rank([q, a_e, margin], [1, 0, 0])
    penalty = margin * (jnp.arange(q.shape[0]) != a_e).astype(q.dtype)
    return jnp.max(q + penalty) - q[a_e]


def cross_entropy_loss(q: jax.Array, a_e: jax.Array) -> jax.Array:
    """The behaviour-cloning loss of one labelled state, the Q-values read as logits:
    -log softmax(q)[a_E]."""
    chex.assert_rank([q, a_e], [1, 0])
    return -jax.nn.log_softmax(q)[a_e]


def double_q_td_error(
    q_tm1: jax.Array,
    a_tm1: jax.Array,
    r_t: jax.Array,
    discount_t: jax.Array,
    q_t_target: jax.Array,
    q_t_online: jax.Array,
) -> jax.Array:
    """td = stop_gradient(y) - q_tm1[a_tm1], y as in `double_q_target`.

    q_tm1: [num_actions], the online network at s_t; a_tm1: int scalar, the action taken.
    """
    chex.assert_rank([q_tm1, a_tm1], [1, 0])
    chex.assert_type(a_tm1, int)
    chex.assert_equal_shape([q_tm1, q_t_online])
    y = jax.lax.stop_gradient(double_q_target(r_t, discount_t, q_t_target, q_t_online))
    return y - q_tm1[a_tm1]


def double_q_loss(
    q_tm1: jax.Array,
    a_tm1: jax.Array,
    r_t: jax.Array,
    discount_t: jax.Array,
    q_t_target: jax.Array,
    q_t_online: jax.Array,
    huber_delta: float | None = None,
) -> jax.Array:
    """0.5 * td^2 for one transition (Huber with `huber_delta` if given); gradients reach
    only q_tm1. Average over the vmapped minibatch at the call site."""
    td = double_q_td_error(q_tm1, a_tm1, r_t, discount_t, q_t_target, q_t_online)
    return _squared_or_huber(td, huber_delta)


def ddpg_critic_target(r_t: jax.Array, discount_t: jax.Array, q_t: jax.Array) -> jax.Array:
    """y = r_t + discount_t * q_t with q_t = Q'(s_{t+1}, mu'(s_{t+1})), target actor and critic.

    All scalars. No stop_gradient here; `ddpg_critic_loss` applies it.
    """
    chex.assert_rank([r_t, discount_t, q_t], 0)
    return r_t + discount_t * q_t


def ddpg_critic_loss(
    q_tm1: jax.Array,
    r_t: jax.Array,
    discount_t: jax.Array,
    q_t: jax.Array,
    huber_delta: float | None = None,
) -> jax.Array:
    """0.5 * (stop_gradient(y) - q_tm1)^2 with q_tm1 = Q(s_t, a_t), y = `ddpg_critic_target`."""
    chex.assert_rank(q_tm1, 0)
    y = jax.lax.stop_gradient(ddpg_critic_target(r_t, discount_t, q_t))
    return _squared_or_huber(y - q_tm1, huber_delta)


def ddpg_actor_loss(q_value: jax.Array) -> jax.Array:
    """-Q(s, mu(s)) for one state: minimising it ascends the critic along the actor's action.

    Differentiate with respect to the actor's parameters only, so the gradient flows through
    the action into the (fixed) critic: d loss / d phi = -dQ/da * d mu / d phi.
    """
    chex.assert_rank(q_value, 0)
    return -q_value
