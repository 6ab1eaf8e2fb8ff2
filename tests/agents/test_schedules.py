import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gdqn_jax.agents.schedules import linear_epsilon, target_init, target_update


@pytest.mark.parametrize(
    "step, expected",
    [(0, 1.0), (2500, 0.775), (5000, 0.55), (10000, 0.1), (10001, 0.1), (50000, 0.1)],
)
def test_linear_epsilon_by_hand(step, expected):
    np.testing.assert_allclose(float(linear_epsilon(step, 1.0, 0.1, 10000)), expected, rtol=1e-6)


def test_linear_epsilon_zero_warmup_is_constant_end():
    steps = jnp.array([0, 1, 100])
    np.testing.assert_allclose(linear_epsilon(steps, 1.0, 0.05, 0), [0.05] * 3, rtol=1e-6)


def test_linear_epsilon_vmaps_over_hyper_parameters():
    start = jnp.array([1.0, 0.5, 1.0])
    end = jnp.array([0.1, 0.0, 0.2])
    warmup = jnp.array([100, 10, 0])
    got = jax.jit(jax.vmap(linear_epsilon, in_axes=(None, 0, 0, 0)))(5, start, end, warmup)
    np.testing.assert_allclose(got, [0.955, 0.25, 0.2], rtol=1e-6)


def _copy_counters(first_period, growth, grow_every, num_counters, round_period=False):
    """The counters 0..num_counters-1 at which a copy happens (one target_update per counter)."""

    @jax.jit
    def run(first_period, growth, grow_every):
        def body(sched, counter):
            return target_update(sched, counter, growth, grow_every, round_period=round_period)

        return jax.lax.scan(body, target_init(first_period), jnp.arange(num_counters))

    sched, do_copy = run(first_period, growth, grow_every)
    return sched, np.flatnonzero(np.asarray(do_copy)).tolist()


def test_expanding_period_copies_at_hand_computed_counters():
    # Periods 10, 12, 14.4 -> 14, 17.28 -> 17, 20.736 -> 21, 24.88 -> 25, 29.86 -> 30, 35.8 -> 36.
    sched, copies = _copy_counters(10.0, 1.2, 1, 200)
    assert copies == [10, 22, 36, 53, 74, 99, 129, 165]
    assert int(sched.copies) == 8
    np.testing.assert_allclose(float(sched.period), 10.0 * 1.2**8, rtol=1e-5)  # unrounded
    assert int(sched.next_copy) == 165 + 43  # round(10 * 1.2^8 = 42.998)


def test_authors_rounding_of_the_period():
    # C <- round(1.2 C): 10, 12, 14, 17, 20, 24, 29, 35.
    sched, copies = _copy_counters(10.0, 1.2, 1, 200, round_period=True)
    assert copies == [10, 22, 36, 53, 73, 97, 126, 161]
    assert float(sched.period) == 42.0  # round(1.2 * 35)


def test_growth_one_is_a_fixed_period():
    _, copies = _copy_counters(10.0, 1.0, 1, 61)
    assert copies == [10, 20, 30, 40, 50, 60]


def test_grow_every_two_grows_only_at_every_second_copy():
    # Periods 10, 10, 12, 12, 14.4, 14.4, 17.28, 17.28, 20.7, 20.7, 24.9
    _, copies = _copy_counters(10.0, 1.2, 2, 200)
    assert copies == [10, 20, 32, 44, 58, 72, 89, 106, 127, 148, 173, 198]


def test_vmap_over_hyper_parameters_equals_solo_runs():
    first = jnp.array([10.0, 10.0, 10.0, 3.0])
    growth = jnp.array([1.2, 1.0, 1.2, 2.0])
    grow_every = jnp.array([1, 1, 2, 1])

    def run(first_period, growth, grow_every):
        def body(sched, counter):
            return target_update(sched, counter, growth, grow_every)

        return jax.lax.scan(body, target_init(first_period), jnp.arange(80))[1]

    do_copy = np.asarray(jax.jit(jax.vmap(run))(first, growth, grow_every))
    got = [np.flatnonzero(row).tolist() for row in do_copy]
    assert got[0] == [10, 22, 36, 53, 74]
    assert got[1] == [10, 20, 30, 40, 50, 60, 70]
    assert got[2] == [10, 20, 32, 44, 58, 72]
    assert got[3] == [3, 9, 21, 45]  # periods 3, 6, 12, 24, 48
    for i in range(4):
        _, solo = _copy_counters(float(first[i]), float(growth[i]), int(grow_every[i]), 80)
        assert got[i] == solo


def test_counter_that_skips_values_copies_once_and_restarts_from_it():
    # Checked every 4 updates: the copy due at 10 happens at 12 and the next is due 12 later.
    sched = target_init(10.0)
    copies = []
    for counter in range(0, 64, 4):
        sched, do_copy = target_update(sched, counter, 1.2, 1)
        if do_copy:
            copies.append(counter)
    assert copies == [12, 24, 40, 60]  # due at 10, 24, 38, 57: the first check at or after


def test_huge_period_saturates_instead_of_overflowing():
    sched = target_init(1e12)
    assert int(sched.next_copy) == 2**31 - 128
    sched, do_copy = target_update(sched, 2**31 - 129, 1.2, 1)
    assert not bool(do_copy)
    # A copy near the top of int32 must not wrap next_copy negative (a copy on every call).
    sched = target_init(5.0)
    sched, do_copy = target_update(sched, 2**31 - 3, 1e10, 1)
    assert bool(do_copy) and int(sched.next_copy) == 2**31 - 1
    _, do_copy = target_update(sched, 2**31 - 2, 1e10, 1)
    assert not bool(do_copy)
