import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax.agents.losses import (
    ddpg_actor_loss,
    ddpg_critic_loss,
    ddpg_critic_target,
    double_q_loss,
    double_q_target,
    double_q_td_error,
)

GAMMA = 0.9

# Three transitions: ordinary, terminated (strike or wall), truncated (time limit).
R_T = np.array([1.0, 50.0, -0.5], np.float32)
TERMINATED = np.array([0.0, 1.0, 0.0], np.float32)
TRUNCATED = np.array([0.0, 0.0, 1.0], np.float32)  # plays no part in the discount
DISCOUNT_T = (GAMMA * (1.0 - TERMINATED)).astype(np.float32)
# The online argmax (1, 0, 2) differs from the target argmax (2, 1, 0) in every row.
Q_T_ONLINE = np.array([[1.0, 3.0, 2.0], [9.0, 1.0, 0.0], [0.0, -1.0, 4.0]], np.float32)
Q_T_TARGET = np.array([[5.0, 2.0, 7.0], [1.0, 8.0, 2.0], [10.0, 3.0, -2.0]], np.float32)
# y = r + discount * q_target[argmax q_online]:
#   1 + 0.9 * 2 = 2.8;   50 (no bootstrap);   -0.5 + 0.9 * (-2) = -2.3
EXPECTED_Y = np.array([2.8, 50.0, -2.3])
Q_TM1 = np.array([[0.5, 2.0, 1.0], [0.0, 40.0, 3.0], [1.0, 2.0, -1.0]], np.float32)
A_TM1 = np.array([0, 1, 2], np.int32)
# td = y - q_tm1[a]: 2.3, 10, -1.3
EXPECTED_TD = np.array([2.3, 10.0, -1.3])


def test_double_q_targets_by_hand():
    y = np.asarray(jax.jit(jax.vmap(double_q_target))(R_T, DISCOUNT_T, Q_T_TARGET, Q_T_ONLINE))
    np.testing.assert_allclose(y, EXPECTED_Y, rtol=1e-6)
    # Plain DQN (max of the target net) would give 7.3, 50, 8.5, and treating the time-limit
    # cut as terminal would give -0.5 for the third: neither passes.


def test_double_q_td_error_and_loss_by_hand():
    args = (Q_TM1, A_TM1, R_T, DISCOUNT_T, Q_T_TARGET, Q_T_ONLINE)
    np.testing.assert_allclose(jax.jit(jax.vmap(double_q_td_error))(*args), EXPECTED_TD, rtol=1e-6)
    loss = jax.jit(jax.vmap(double_q_loss))(*args)
    np.testing.assert_allclose(loss, 0.5 * EXPECTED_TD**2, rtol=1e-6)  # 2.645, 50, 0.845


def test_huber_is_quadratic_inside_and_linear_outside_delta():
    args = (Q_TM1, A_TM1, R_T, DISCOUNT_T, Q_T_TARGET, Q_T_ONLINE)
    loss = jax.jit(jax.vmap(lambda *a: double_q_loss(*a, huber_delta=2.0)))(*args)
    # |td| = 2.3 and 10 are past delta: 2 (|td| - 1); 1.3 is inside: 0.5 * 1.3^2.
    np.testing.assert_allclose(loss, [2.6, 18.0, 0.845], rtol=1e-6)


def test_gradient_flows_only_into_q_tm1():
    def mean_loss(q_tm1, q_t_target, q_t_online, r_t):
        losses = jax.vmap(double_q_loss)(q_tm1, A_TM1, r_t, DISCOUNT_T, q_t_target, q_t_online)
        return losses.mean()

    grads = jax.jit(jax.grad(mean_loss, argnums=(0, 1, 2, 3)))(Q_TM1, Q_T_TARGET, Q_T_ONLINE, R_T)
    d_q_tm1, d_target, d_online, d_r = grads
    expected = np.zeros((3, 3))
    expected[np.arange(3), np.asarray(A_TM1)] = -EXPECTED_TD / 3.0  # d(0.5 td^2)/dq = -td
    np.testing.assert_allclose(d_q_tm1, expected, rtol=1e-6)
    np.testing.assert_array_equal(d_target, 0.0)
    np.testing.assert_array_equal(d_online, 0.0)
    np.testing.assert_array_equal(d_r, 0.0)


def test_gradient_through_a_shared_network_is_only_the_online_term():
    # One linear "network" q(s) = w * s used for q_tm1, q_t_online and q_t_target alike:
    # the gradient must be that of 0.5 (y - w s_tm1[a])^2 with y held fixed.
    s_tm1 = jnp.array([1.0, 2.0])
    s_t = jnp.array([3.0, -1.0])

    def loss(w):
        q = lambda s: w * s
        return double_q_loss(q(s_tm1), jnp.int32(1), 1.0, GAMMA, q(s_t), q(s_t))

    w = 0.5
    y = 1.0 + GAMMA * w * 3.0  # online argmax is action 0
    expected = -(y - w * 2.0) * 2.0
    np.testing.assert_allclose(jax.jit(jax.grad(loss))(w), expected, rtol=1e-6)


def test_ddpg_critic_target_and_loss_by_hand():
    q_t = np.array([4.0, 7.0, -3.0], np.float32)
    y = jax.jit(jax.vmap(ddpg_critic_target))(R_T, DISCOUNT_T, q_t)
    np.testing.assert_allclose(y, [1.0 + 3.6, 50.0, -0.5 - 2.7], rtol=1e-6)
    q_tm1 = np.array([4.0, 45.0, -2.0], np.float32)
    value_and_grads = jax.vmap(jax.value_and_grad(ddpg_critic_loss, argnums=(0, 3)))
    loss, (d_q_tm1, d_q_t) = jax.jit(value_and_grads)(q_tm1, R_T, DISCOUNT_T, q_t)
    np.testing.assert_allclose(loss, 0.5 * np.array([0.6, 5.0, -1.2]) ** 2, rtol=1e-5)
    np.testing.assert_allclose(d_q_tm1, [-0.6, -5.0, 1.2], rtol=1e-5)
    np.testing.assert_array_equal(d_q_t, 0.0)


def test_ddpg_actor_loss_ascends_the_critic():
    # Critic Q(a) = -(a - 3)^2: the actor-loss gradient in a is -dQ/da = 2 (a - 3), so a
    # gradient step moves the action towards the critic's maximum at 3.
    critic = lambda a: -jnp.square(a - 3.0)
    grad = jax.jit(jax.grad(lambda a: ddpg_actor_loss(critic(a))))
    np.testing.assert_allclose(grad(jnp.float32(1.0)), -4.0)
    np.testing.assert_allclose(float(ddpg_actor_loss(jnp.float32(2.5))), -2.5)
    a = np.float32(0.0)
    for _ in range(50):
        a = a - np.float32(0.1) * np.asarray(grad(a))
    np.testing.assert_allclose(a, 3.0, atol=1e-3)
