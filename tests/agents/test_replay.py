# JAX work runs jitted (one compile per function and shape) and the test data are built with
# numpy: op-by-op dispatch would compile every primitive separately and dominate the suite.
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax.agents.replay import Transition, make_replay


def _transition(i, action_dim=None):
    """A transition whose every field encodes the integer i (numpy leaves, or arrays of i)."""
    i = np.asarray(i)
    if action_dim is None:
        action = i.astype(np.int32)
    else:
        action = np.repeat(i[..., None], action_dim, -1).astype(np.float32)
    return Transition(
        obs=np.repeat(i[..., None], 8, -1).astype(np.float32),
        action=action,
        reward=(100.0 + i).astype(np.float32),
        next_obs=np.repeat(-i[..., None], 8, -1).astype(np.float32),
        terminated=(i % 2 == 1),
    )


@functools.cache
def _jit(fn):
    return jax.jit(fn)


def _many_samples(replay, state, seed, num):
    """num independent minibatches from one buffer: leaves [num, batch_size, ...]."""

    @jax.jit
    def run(state):
        keys = jax.random.split(jax.random.key(seed), num)
        return jax.vmap(replay.sample, in_axes=(None, 0))(state, keys)

    return run(state)


def _fill(replay, values, state=None, action_dim=None):
    if state is None:
        state = replay.init(_transition(0, action_dim))
    for v in values:
        state = _jit(replay.add)(state, _transition(v, action_dim))
    return state


@pytest.mark.parametrize(
    "capacity, batch_size, name",
    [(0, 1, "capacity"), (4, 0, "batch_size"), (4, 5, "batch_size"), (4.0, 2, "capacity")],
)
def test_bad_arguments_raise_value_error_naming_them(capacity, batch_size, name):
    with pytest.raises(ValueError, match=name):
        make_replay(capacity, batch_size)


def test_init_allocates_capacity_slots_of_each_leaf():
    replay = make_replay(capacity=5, batch_size=2)
    state = replay.init(_transition(3))
    assert state.data.obs.shape == (5, 8) and state.data.obs.dtype == jnp.float32
    assert state.data.action.shape == (5,) and state.data.action.dtype == jnp.int32
    assert state.data.terminated.dtype == jnp.bool_
    assert int(state.size) == 0 and int(state.insert_pos) == 0
    assert not np.any(state.data.obs)  # the example's values are not stored


def test_wrap_around_overwrites_the_oldest_slot_and_size_saturates():
    replay = make_replay(capacity=4, batch_size=2)
    state = replay.init(_transition(0))
    sizes, positions = [], []
    for v in range(1, 7):  # 1..6 into 4 slots: 5 and 6 overwrite 1 and 2
        state = _jit(replay.add)(state, _transition(v))
        sizes.append(int(state.size))
        positions.append(int(state.insert_pos))
    assert sizes == [1, 2, 3, 4, 4, 4]
    assert positions == [1, 2, 3, 0, 1, 2]
    np.testing.assert_array_equal(state.data.action, [5, 6, 3, 4])
    np.testing.assert_array_equal(state.data.obs[:, 0], [5, 6, 3, 4])
    np.testing.assert_array_equal(state.data.next_obs[:, 0], [-5, -6, -3, -4])
    np.testing.assert_array_equal(state.data.reward, [105, 106, 103, 104])
    np.testing.assert_array_equal(state.data.terminated, [True, False, True, False])


def test_sampling_returns_only_written_slots_uniformly():
    replay = make_replay(capacity=16, batch_size=8)
    state = _fill(replay, [1, 2, 3, 4, 5])
    batch = _many_samples(replay, state, 0, 500)
    assert batch.obs.shape == (500, 8, 8)
    actions = np.asarray(batch.action).ravel()
    assert set(actions) == {1, 2, 3, 4, 5}  # never an unwritten (zero) slot
    # The fields of a sampled transition stay together.
    np.testing.assert_array_equal(batch.reward, 100.0 + batch.action)
    np.testing.assert_array_equal(batch.obs[..., 3], batch.action)
    freq = np.bincount(actions, minlength=6)[1:] / actions.size
    np.testing.assert_allclose(freq, 0.2, atol=0.02)  # 4000 draws: sd 0.006


def test_sampling_after_wrap_covers_every_slot():
    replay = make_replay(capacity=4, batch_size=4)
    state = _fill(replay, range(1, 7))
    actions = np.asarray(_many_samples(replay, state, 1, 100).action)
    assert set(actions.ravel()) == {3, 4, 5, 6}


def test_add_batch_equals_successive_adds():
    replay = make_replay(capacity=5, batch_size=2)
    add_batch = jax.jit(replay.add_batch)
    for start, num in [(0, 3), (3, 4), (2, 5), (1, 12)]:  # partial, wrapping, exact, > capacity
        base = _fill(replay, range(10, 10 + start))
        got = add_batch(base, _transition(np.arange(50, 50 + num)))
        want = _fill(replay, range(50, 50 + num), state=base)
        jax.tree.map(np.testing.assert_array_equal, got, want)


def test_float_action_vectors_for_ddpg():
    replay = make_replay(capacity=3, batch_size=2)
    state = _fill(replay, [1, 2, 3, 4], action_dim=2)
    assert state.data.action.shape == (3, 2) and state.data.action.dtype == jnp.float32
    np.testing.assert_array_equal(state.data.action[:, 1], [4, 2, 3])
    batch = _jit(replay.sample)(state, jax.random.key(0))
    assert batch.action.shape == (2, 2)
    assert set(np.asarray(batch.action[:, 0])) <= {2.0, 3.0, 4.0}


def test_mismatched_transition_is_rejected():
    replay = make_replay(capacity=3, batch_size=2)
    state = replay.init(_transition(0))
    with pytest.raises(ValueError, match="shape"):
        replay.add(state, _transition(1, action_dim=2))  # float [2] action into an int slot


def test_jit_equals_no_jit():
    replay = make_replay(capacity=4, batch_size=3)
    state = _fill(replay, [1, 2, 3])
    eager_state = replay.add(state, _transition(9))
    jit_state = jax.jit(replay.add)(state, _transition(9))
    jax.tree.map(np.testing.assert_array_equal, eager_state, jit_state)
    key = jax.random.key(3)
    jax.tree.map(
        np.testing.assert_array_equal,
        replay.sample(eager_state, key),
        jax.jit(replay.sample)(eager_state, key),
    )


def _select(mask, new, old):
    """Per buffer (leading axis), new where mask else old."""
    return jax.tree.map(
        lambda n, o: jnp.where(mask.reshape((-1,) + (1,) * (n.ndim - 1)), n, o), new, old
    )


def test_vmap_over_a_batch_of_buffer_states():
    replay = make_replay(capacity=3, batch_size=3)
    num_buffers, num_minibatches = 4, 20
    buffer_ids = np.arange(num_buffers)
    keys = jax.random.split(jax.random.key(4), (num_buffers, num_minibatches))

    @jax.jit
    def run(keys):
        states = jax.vmap(lambda _: replay.init(_transition(0)))(buffer_ids)
        # At step s buffer b is offered 10 b + s + 1 and keeps it if b >= s, so buffer b holds
        # the b + 1 values 10 b + 1, ..., 10 b + b + 1 (buffer 3 wraps: 31 is overwritten).
        for step in range(num_buffers):
            new = jax.vmap(replay.add)(states, _transition(10 * buffer_ids + step + 1))
            states = _select(buffer_ids >= step, new, states)
        many = jax.vmap(replay.sample, in_axes=(None, 0))  # minibatches from one buffer
        return states, jax.vmap(many)(states, keys)

    states, batch = run(keys)
    np.testing.assert_array_equal(states.size, [1, 2, 3, 3])
    np.testing.assert_array_equal(states.insert_pos, [1, 2, 0, 1])
    assert batch.action.shape == (num_buffers, num_minibatches, 3)
    expected_sets = [{1}, {11, 12}, {21, 22, 23}, {32, 33, 34}]
    for b, expected in enumerate(expected_sets):
        assert set(np.asarray(batch.action[b]).ravel()) == expected
    # Each vmapped buffer samples exactly as the same buffer alone.
    solo = _jit(replay.sample)(jax.tree.map(lambda x: x[2], states), keys[2, 5])
    np.testing.assert_array_equal(solo.action, batch.action[2, 5])
