"""The threading layout chosen for a run before JAX starts (gdqn_jax.threads.plan), and the
idlest core taken from two /proc/stat snapshots (gdqn_jax.threads.idlest_core)."""

from gdqn_jax import threads


def _stat(*cores: tuple[int, int, int]) -> str:
    """A /proc/stat text with one `cpuN` line per (user, idle, iowait), other fields fixed."""
    lines = []
    for n, (user, idle, iowait) in enumerate(cores):
        # user nice system idle iowait irq softirq steal guest guest_nice
        lines.append(f"cpu{n} {user} 0 10 {idle} {iowait} 0 0 0 0 0")
    total = [sum(c[i] for c in cores) for i in range(3)]
    head = f"cpu  {total[0]} 0 {10 * len(cores)} {total[1]} {total[2]} 0 0 0 0 0"
    return "\n".join([head, *lines, "intr 1 0 0", "ctxt 42", "btime 1700000000",
                      "processes 9", "procs_running 2", "procs_blocked 0", ""])


# Before: both cores at (user 1000, idle 5000, iowait 50). Over the interval (15 ticks a core):
# core 1 busy (14 user, 1 idle) and core 0 idle (1 user, 14 idle); BUSY1 the reverse.
BEFORE = _stat((1000, 5000, 50), (1000, 5000, 50))
BUSY1 = _stat((1001, 5014, 50), (1014, 5001, 50))
BUSY0 = _stat((1014, 5001, 50), (1001, 5014, 50))


def test_a_batch_the_cores_divide_gets_one_host_device_per_core():
    assert threads.plan(2, [0, 1], pid=7) == {"devices": 2}
    assert threads.plan(8, [0, 1, 2, 3], pid=7) == {"devices": 4}


def test_any_other_batch_is_pinned_to_the_idlest_core_else_by_pid():
    assert threads.plan(1, [0, 1], pid=5, idlest=0) == {"pin": 0}
    assert threads.plan(3, [2, 5], pid=4, idlest=5) == {"pin": 5}
    # no measurement, or one of a core it may not use: the process id picks
    assert threads.plan(1, [0, 1], pid=4) == {"pin": 0}
    assert threads.plan(1, [0, 1], pid=5) == {"pin": 1}
    assert threads.plan(3, [2, 5], pid=5) == {"pin": 5}  # the allowed cores, not 0..n-1
    assert threads.plan(3, [2, 5], pid=5, idlest=0) == {"pin": 5}


def test_one_core_or_an_empty_batch_changes_nothing():
    assert threads.plan(4, [3], pid=0) == {}
    assert threads.plan(0, [0, 1], pid=0) == {}


def test_the_idlest_core_is_taken():
    assert threads.idlest_core(BEFORE, BUSY1, [0, 1]) == 0
    assert threads.idlest_core(BEFORE, BUSY0, [0, 1]) == 1
    busy = threads.busy_fractions(BEFORE, BUSY1)
    assert busy == {0: 1 / 15, 1: 14 / 15}


def test_busy_counts_system_irq_and_steal_but_not_idle_or_iowait():
    # core 0: 10 ticks, all iowait (not busy); core 1: 10 ticks, 2 of them steal (busy)
    before = "cpu0 0 0 0 0 0 0 0 0 0 0\ncpu1 0 0 0 0 0 0 0 0 0 0\n"
    after = "cpu0 0 0 0 0 10 0 0 0 0 0\ncpu1 0 0 0 8 0 0 0 2 0 0\n"
    assert threads.busy_fractions(before, after) == {0: 0.0, 1: 0.2}
    assert threads.idlest_core(before, after, [0, 1]) == 0


def test_a_core_outside_the_affinity_set_is_never_taken():
    # cores 0..2; core 0 the idlest, but the process may use only 1 and 2 (2 the less busy)
    before = _stat((100, 100, 0), (100, 100, 0), (100, 100, 0))
    after = _stat((100, 120, 0), (115, 105, 0), (110, 110, 0))
    assert threads.idlest_core(before, after, [0, 1, 2]) == 0
    assert threads.idlest_core(before, after, [1, 2]) == 2
    assert threads.idlest_core(before, after, {2, 1}) == 2
    # an allowed core that the snapshots do not show: no choice (the caller falls back)
    assert threads.idlest_core(before, after, [1, 3]) is None


def test_ties_go_to_the_lowest_core():
    tied = _stat((1005, 5010, 50), (1005, 5010, 50))
    assert threads.idlest_core(BEFORE, tied, [0, 1]) == 0
    assert threads.idlest_core(BEFORE, tied, [1, 0]) == 0
    idle = _stat((100, 100, 0), (100, 100, 0), (100, 100, 0), (100, 100, 0))
    idle_after = _stat((100, 120, 0), (105, 115, 0), (100, 120, 0), (100, 130, 0))
    assert threads.idlest_core(idle, idle_after, [1, 2, 3]) == 2  # 2 and 3 both 0% busy


def test_malformed_or_unmeasured_snapshots_give_no_choice():
    for bad in ["", "garbage\n", "cpu  1 2 3 4\n", "cpu0 1 2 x 4 5\n", "cpu0 1 2\n",
                "cpu0 1 2 3 -4 5\n"]:
        assert threads.idlest_core(BEFORE, bad, [0, 1]) is None, bad
        assert threads.idlest_core(bad, BUSY1, [0, 1]) is None, bad
    assert threads.idlest_core(BEFORE, BUSY1.replace("cpu0", "cpuX"), [0, 1]) is None
    assert threads.idlest_core(BEFORE, BEFORE, [0, 1]) is None  # no ticks between them
    assert threads.idlest_core(BEFORE, BUSY1, []) is None
    # the fallback the caller then applies: the core the process id picks
    core = threads.idlest_core(BEFORE, "garbage", [0, 1])
    assert threads.plan(1, [0, 1], pid=5, idlest=core) == {"pin": 1}


def test_four_field_lines_of_old_kernels_are_read():
    before = "cpu  0 0 0 0\ncpu0 0 0 0 0\ncpu1 0 0 0 0\n"
    after = "cpu  12 0 0 8\ncpu0 2 0 0 8\ncpu1 10 0 0 0\n"
    assert threads.idlest_core(before, after, [0, 1]) == 0


def test_configure_pins_to_the_idlest_core_and_says_so(monkeypatch):
    calls = iter([BEFORE, BUSY1])
    pinned = []
    monkeypatch.delenv("GDQN_THREADS", raising=False)
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    monkeypatch.setattr(threads, "_backend_started", lambda: False)
    monkeypatch.setattr(threads, "_read_proc_stat", lambda: next(calls))
    monkeypatch.setattr(threads.time, "sleep", lambda s: None)
    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.setattr(threads.os, "sched_setaffinity", lambda pid, c: pinned.append(c),
                        raising=False)
    monkeypatch.setattr(threads.os, "getpid", lambda: 5)  # the process id would pick core 1
    assert threads.configure(1) == "pinned to core 0 (the idlest: 7% busy)"
    assert pinned == [{0}]


def test_configure_falls_back_to_the_process_id_and_says_so(monkeypatch):
    pinned = []
    monkeypatch.delenv("GDQN_THREADS", raising=False)
    monkeypatch.delenv("XLA_FLAGS", raising=False)
    monkeypatch.setattr(threads, "_backend_started", lambda: False)
    monkeypatch.setattr(threads, "_read_proc_stat", lambda: None)
    monkeypatch.setattr(threads.time, "sleep", lambda s: None)
    monkeypatch.setattr(threads.os, "sched_getaffinity", lambda pid: {0, 1}, raising=False)
    monkeypatch.setattr(threads.os, "sched_setaffinity", lambda pid, c: pinned.append(c),
                        raising=False)
    monkeypatch.setattr(threads.os, "getpid", lambda: 5)
    said = threads.configure(1)
    assert said.startswith("pinned to core 1 (by process id")
    assert "/proc/stat" in said
    assert pinned == [{1}]


def test_configure_leaves_a_started_backend_and_an_explicit_choice_alone(monkeypatch):
    import jax

    jax.devices()  # the backend is up in the test process
    monkeypatch.delenv("GDQN_THREADS", raising=False)
    assert threads.configure(1) == "unchanged"
    monkeypatch.setenv("GDQN_THREADS", "xla")
    assert threads.configure(1).startswith("left to XLA")
