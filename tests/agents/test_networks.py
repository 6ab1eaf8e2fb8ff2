# Each test runs its JAX work in one jitted function: op-by-op dispatch would compile every
# primitive separately and dominate the suite's time.
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax.agents.networks import Actor, Critic, QNetwork

OBS_SCALE = np.array([20.0, 10.0, 10.0, 10.0, 20.0, 15.0, 10.0, 15.0], np.float32)
OBS_OFFSET = np.array([-17.0, 0.0, 0.0, 0.0, -5.0, 0.0, 0.0, 0.0], np.float32)


def _obs(seed, batch=(6,)):
    return (10.0 * np.random.default_rng(seed).normal(size=(*batch, 8))).astype(np.float32)


def test_q_network_has_the_papers_layers_and_batches():
    net = QNetwork()
    shapes = jax.eval_shape(net.init, jax.random.key(0), jnp.zeros(8))
    kernels = [shapes["params"]["torso"][f"Dense_{i}"]["kernel"].shape for i in range(4)]
    assert kernels == [(8, 100), (100, 100), (100, 40), (40, 25)]

    obs = _obs(1, (3, 5))

    @jax.jit
    def run(obs):
        params = net.init(jax.random.key(0), jnp.zeros(8))
        return net.apply(params, obs), net.apply(params, obs[2, 4])

    q, q_single = run(obs)
    assert q.shape == (3, 5, 25) and q.dtype == jnp.float32
    # Leading axes are pure batch axes: the batched call equals the per-example call.
    np.testing.assert_allclose(q[2, 4], q_single, rtol=1e-5, atol=1e-5)


def test_q_network_is_relu_mlp_by_hand():
    net = QNetwork(hidden=(3,), num_actions=2)
    obs = _obs(2, ())

    @jax.jit
    def run(obs):
        params = net.init(jax.random.key(0), jnp.zeros(8))
        return params["params"]["torso"], net.apply(params, obs)

    p, q = run(obs)
    hidden = np.maximum(obs @ p["Dense_0"]["kernel"] + p["Dense_0"]["bias"], 0.0)
    expected = hidden @ p["Dense_1"]["kernel"] + p["Dense_1"]["bias"]
    np.testing.assert_allclose(q, expected, rtol=1e-5, atol=1e-5)


def test_q_network_input_scaling_equals_prescaled_input():
    net = QNetwork(hidden=(16, 16), num_actions=5)
    obs = _obs(3)

    @jax.jit
    def run(obs):
        params = net.init(jax.random.key(0), jnp.zeros(8))
        return (
            net.apply(params, obs, obs_scale=OBS_SCALE, obs_offset=OBS_OFFSET),
            net.apply(params, (obs - OBS_OFFSET) / OBS_SCALE),
            net.apply(params, obs, obs_scale=OBS_SCALE),
            net.apply(params, obs / OBS_SCALE),
        )

    scaled, plain, scale_only, plain_scale_only = run(obs)
    np.testing.assert_allclose(scaled, plain, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(scale_only, plain_scale_only, rtol=1e-5, atol=1e-6)
    # Scaling adds no parameters, so the same params serve both calls.
    with_scale = jax.eval_shape(net.init, jax.random.key(0), jnp.zeros(8), OBS_SCALE, OBS_OFFSET)
    without = jax.eval_shape(net.init, jax.random.key(0), jnp.zeros(8))
    assert jax.tree.structure(with_scale) == jax.tree.structure(without)


def test_scale_is_traceable():
    net = QNetwork(hidden=(8,), num_actions=3)
    obs = _obs(4, ())
    scales = np.stack([OBS_SCALE, 2.0 * OBS_SCALE])

    @jax.jit
    def run(obs, scales):
        params = net.init(jax.random.key(0), jnp.zeros(8))
        vmapped = jax.vmap(lambda s: net.apply(params, obs, obs_scale=s))(scales)
        return vmapped, net.apply(params, obs / scales[1])

    vmapped, plain = run(obs, scales)
    np.testing.assert_allclose(vmapped[1], plain, rtol=1e-5)
    assert not np.allclose(vmapped[0], vmapped[1])


def test_actor_respects_per_axis_limits_and_scales_linearly():
    actor = Actor(hidden=(16, 16), action_dim=2)
    max_action = np.array([10.0, 4.0], np.float32)
    obs = _obs(5, (256,))

    @jax.jit
    def run(obs, max_action):
        params = actor.init(jax.random.key(0), jnp.zeros(8), max_action)
        # Blow the weights up so tanh saturates: the limits must still hold.
        params = jax.tree.map(lambda x: 1e3 * x, params)
        return actor.apply(params, obs, max_action), actor.apply(params, obs, 2.0 * max_action)

    a, a_doubled = run(obs, max_action)
    assert a.shape == (256, 2)
    assert np.all(np.abs(a) <= max_action)
    assert np.abs(a[:, 0]).max() > 9.0 and np.abs(a[:, 1]).max() > 3.6  # reaches the limits
    np.testing.assert_allclose(a_doubled, 2.0 * a, rtol=1e-6)


def test_actor_initial_policy_is_near_zero():
    actor = Actor()
    max_action = np.array([10.0, 10.0], np.float32)

    @jax.jit
    def run(obs):
        params = actor.init(jax.random.key(0), jnp.zeros(8), max_action)
        return actor.apply(params, obs, max_action)

    # The last layer starts at U(-3e-3, 3e-3), far from the saturated tanh.
    assert np.abs(run(_obs(6, (64,)))).max() < 2.0


def test_critic_is_scalar_and_scales_only_the_observation():
    critic = Critic(hidden=(16, 16))
    shapes = jax.eval_shape(critic.init, jax.random.key(0), jnp.zeros(8), jnp.zeros(2))
    assert shapes["params"]["torso"]["Dense_0"]["kernel"].shape == (10, 16)
    obs = _obs(7)
    action = np.random.default_rng(8).uniform(-10.0, 10.0, (6, 2)).astype(np.float32)

    @jax.jit
    def run(obs, action):
        params = critic.init(jax.random.key(0), jnp.zeros(8), jnp.zeros(2))
        return (
            critic.apply(params, obs, action, OBS_SCALE, OBS_OFFSET),
            critic.apply(params, (obs - OBS_OFFSET) / OBS_SCALE, action),
            critic.apply(params, obs, action + 5.0, OBS_SCALE, OBS_OFFSET),
        )

    q, plain, shifted = run(obs, action)
    assert q.shape == (6,)
    np.testing.assert_allclose(q, plain, rtol=1e-5, atol=1e-7)
    assert not np.allclose(q, shifted)  # Q depends on the action: it is an input, not ignored


@pytest.mark.parametrize(
    "build, name",
    [
        (lambda: QNetwork(num_actions=0), "num_actions"),
        (lambda: QNetwork(hidden=(100, 0)), "hidden"),
        (lambda: Actor(action_dim=-1), "action_dim"),
        (lambda: Critic(hidden=(4.5,)), "hidden"),
    ],
)
def test_bad_sizes_raise_value_error_naming_the_argument(build, name):
    with pytest.raises(ValueError, match=name):
        build()
