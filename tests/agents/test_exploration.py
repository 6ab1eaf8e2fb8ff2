import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax.agents.exploration import (
    OUState,
    epsilon_greedy,
    ou_init,
    ou_stationary_variance,
    ou_step,
)


def _ou_paths(key, num_paths, num_steps, x0, theta, sigma, dt, mu):
    """x_t for t = 1..num_steps of num_paths independent processes, as one [num_paths] state:
    returns [num_steps, num_paths]."""

    @jax.jit
    def run(key):
        def body(state, step_key):
            state = ou_step(state, step_key, theta, sigma, dt, mu)
            return state, state.x

        return jax.lax.scan(body, ou_init(num_paths, x0), jax.random.split(key, num_steps))[1]

    return np.asarray(run(key))


def test_init_and_step_keep_shape():
    state = ou_init(2)
    np.testing.assert_array_equal(state.x, [0.0, 0.0])
    new = ou_step(state, jax.random.key(0), 0.5, 15.0, 0.05)
    assert new.x.shape == (2,) and new.x.dtype == jnp.float32
    assert not np.allclose(new.x, 0.0)


def test_zero_noise_step_by_hand():
    # x' = x + theta (mu - x) dt: from 4 towards mu = 1 at theta dt = 0.1 gives 4 - 0.3.
    new = ou_step(OUState(x=jnp.array([4.0, -2.0])), jax.random.key(0), 2.0, 0.0, 0.05, 1.0)
    np.testing.assert_allclose(new.x, [3.7, -1.7], rtol=1e-6)


def test_mean_reverts_geometrically():
    theta, sigma, dt, mu, x0 = 0.5, 0.3, 0.05, 1.0, 5.0
    xs = _ou_paths(jax.random.key(0), 4096, 40, x0, theta, sigma, dt, mu)
    t = np.arange(1, 41)
    expected = mu + (1.0 - theta * dt) ** t * (x0 - mu)
    # sd of each mean <= sqrt(stationary var / 4096) ~ 0.005; the mean moves from 5 to 2.45.
    np.testing.assert_allclose(xs.mean(axis=1), expected, atol=0.025)


def test_stationary_variance_small_dt_matches_continuous_limit():
    theta, sigma, dt = 1.0, 1.0, 0.01
    xs = _ou_paths(jax.random.key(1), 65536, 400, 0.0, theta, sigma, dt, 0.0)
    # After 400 steps the start is forgotten ((1 - theta dt)^800 ~ 3e-4); sd of the estimate
    # is sqrt(2 / 65536) ~ 0.55 %.
    var = float(np.var(xs[-1]))
    np.testing.assert_allclose(var, sigma**2 / (2.0 * theta), rtol=0.03)
    np.testing.assert_allclose(var, float(ou_stationary_variance(theta, sigma, dt)), rtol=0.025)


def test_stationary_variance_large_dt_matches_the_exact_discrete_formula():
    theta, sigma, dt = 2.0, 3.0, 0.25  # theta dt = 0.5: exact 3, continuous limit 2.25
    xs = _ou_paths(jax.random.key(2), 65536, 40, 0.0, theta, sigma, dt, 0.0)
    exact = float(ou_stationary_variance(theta, sigma, dt))
    np.testing.assert_allclose(exact, sigma**2 * dt / (1.0 - (1.0 - theta * dt) ** 2), rtol=1e-6)
    np.testing.assert_allclose(exact, 3.0, rtol=1e-6)
    np.testing.assert_allclose(float(np.var(xs[-1])), exact, rtol=0.025)


def test_stationary_variance_helper_tends_to_continuous_limit():
    theta, sigma = 0.5, 15.0
    limit = sigma**2 / (2.0 * theta)
    for dt, rtol in [(1e-2, 3e-3), (1e-4, 3e-5), (1e-6, 1e-6)]:
        np.testing.assert_allclose(
            float(ou_stationary_variance(theta, sigma, dt)), limit, rtol=rtol
        )


@jax.jit
def _epsilon_greedy_rows(q, epsilon):
    """One epsilon-greedy action per row of q [n, A], each with its own key."""
    keys = jax.random.split(jax.random.key(5), q.shape[0])
    return jax.vmap(epsilon_greedy, in_axes=(0, 0, None))(keys, q, epsilon)


def test_epsilon_zero_is_greedy():
    q = np.random.default_rng(3).normal(size=(200, 25)).astype(np.float32)
    actions = _epsilon_greedy_rows(q, 0.0)
    assert actions.dtype == jnp.int32
    np.testing.assert_array_equal(actions, np.argmax(q, axis=1))


@pytest.mark.parametrize("epsilon", [1.0, 0.3])
def test_exploration_frequencies(epsilon):
    num_actions, n = 5, 20000
    q = np.array([0.0, 1.0, 3.0, 2.0, -1.0], np.float32)  # greedy action 2
    actions = _epsilon_greedy_rows(np.broadcast_to(q, (n, num_actions)), epsilon)
    freq = np.bincount(np.asarray(actions), minlength=num_actions) / n
    expected = np.full(num_actions, epsilon / num_actions)
    expected[2] += 1.0 - epsilon
    np.testing.assert_allclose(freq, expected, atol=0.015)  # sd <= 0.0035
