"""The threading layout chosen for a run before JAX starts (gdqn_jax.threads.plan)."""

from gdqn_jax import threads


def test_a_batch_the_cores_divide_gets_one_host_device_per_core():
    assert threads.plan(2, [0, 1], pid=7) == {"devices": 2}
    assert threads.plan(8, [0, 1, 2, 3], pid=7) == {"devices": 4}


def test_any_other_batch_is_pinned_to_one_core_chosen_by_pid():
    assert threads.plan(1, [0, 1], pid=4) == {"pin": 0}
    assert threads.plan(1, [0, 1], pid=5) == {"pin": 1}
    assert threads.plan(3, [2, 5], pid=5) == {"pin": 5}  # the allowed cores, not 0..n-1


def test_one_core_or_an_empty_batch_changes_nothing():
    assert threads.plan(4, [3], pid=0) == {}
    assert threads.plan(0, [0, 1], pid=0) == {}


def test_configure_leaves_a_started_backend_and_an_explicit_choice_alone(monkeypatch):
    import jax

    jax.devices()  # the backend is up in the test process
    monkeypatch.delenv("GDQN_THREADS", raising=False)
    assert threads.configure(1) == "unchanged"
    monkeypatch.setenv("GDQN_THREADS", "xla")
    assert threads.configure(1).startswith("left to XLA")
