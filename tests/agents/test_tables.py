"""Many tables per seed, several updates per step and n-step targets.

- One table with one update per step is the one-table trainer: a frozen copy of the program
  before the many-tables trainer (tests/reference/one_table.py) gives the same bits, compiled
  in the same process.
- With learning off, table k of N stores exactly the transitions a one-table run stores from
  that table's state and key: the vmapped acting is the single-table acting.
- The n-step return and the replay windows, by hand, with a terminal and a truncation inside
  the window; the n-step targets of the trainer's own buffer, by a loop over its rows.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import gdqn_jax
from gdqn_jax import cli
from gdqn_jax.agents import losses, replay
from gdqn_jax.agents.gdqn import TrainConfig, TrainState, make_hparams, make_train

# The two runs the golden metrics files were once written from (the second counts the target
# period in episodes and guides half the episodes), shortened to two chunks each.
REFERENCE_RUNS = {
    "updates": dict(config=dict(chunk_steps=400, total_steps=800, buffer_size=1000,
                                learning_starts=200, hidden=(16, 16)),
                    env=dict(max_steps_in_episode=40),
                    hparams=[dict(learning_rate=2.5e-4), dict(learning_rate=1e-3)]),
    "episodes": dict(config=dict(chunk_steps=400, total_steps=800, buffer_size=1000,
                                 learning_starts=300, target_unit="episodes", hidden=(16, 16)),
                     env=dict(),
                     hparams=[dict(target_first=3, eps_p=0.5)]),
}


def _assert_same_bits(ref, new, what):
    ref_leaves, ref_tree = jax.tree.flatten(ref)
    new_leaves, new_tree = jax.tree.flatten(new)
    assert len(ref_leaves) == len(new_leaves), what
    for i, (a, b) in enumerate(zip(ref_leaves, new_leaves, strict=True)):
        a, b = _raw(a), _raw(b)
        assert a.dtype == b.dtype and a.shape == b.shape, f"{what}: leaf {i}"
        # the bytes, so that -0.0 against 0.0 or one NaN payload against another also differ
        np.testing.assert_array_equal(a.view(np.uint8), b.view(np.uint8),
                                      err_msg=f"{what}: leaf {i}")


def _raw(x):
    x = jnp.asarray(x)
    return np.atleast_1d(np.asarray(
        jax.random.key_data(x) if jnp.issubdtype(x.dtype, jax.dtypes.prng_key) else x))


@pytest.mark.integration
@pytest.mark.same_bits
@pytest.mark.parametrize("name", sorted(REFERENCE_RUNS))
def test_one_table_is_the_frozen_one_table_program_bit_for_bit(name):
    """The trainer with one table, one update per step and one-step targets against the frozen
    copy of the program before the many-tables trainer (tests/reference/one_table.py), compiled
    in this process: every leaf of the state and of the chunk metrics, bit for bit, after each
    of two chunks. As the runner compiles them: a batch of two under vmap (the learning gate's
    cond becomes a select) for the run with two learning rates, one seed's own program for
    the other."""
    from reference.one_table import make_reference

    run = REFERENCE_RUNS[name]
    env, params = gdqn_jax.make(**run["env"])
    cfg = TrainConfig.from_settings(num_eval_layouts=2, **run["config"])
    trainer = make_train(cfg, env, params)
    ref_init, ref_chunk = make_reference(cfg, env, params)
    hps = [make_hparams("gdqn", **h) for h in run["hparams"]]
    if len(hps) > 1:  # the points of a sweep, one seed each, in one vmapped program
        hp = jax.tree.map(lambda *x: jnp.stack(x), *hps)
        key = jax.random.split(jax.random.key(0), len(hps))
        wrap = jax.vmap
    else:
        hp, key, wrap = hps[0], jax.random.key(3), (lambda f: f)
    out = {}
    for what, init, chunk in (("ref", ref_init, ref_chunk),
                              ("new", trainer.init, trainer.run_chunk)):
        init, chunk = jax.jit(wrap(init)), jax.jit(wrap(chunk))
        ts = init(key, hp)
        ts, m1 = chunk(ts, hp)
        ts, m2 = chunk(ts, hp)
        out[what] = ts, tuple(m1) + tuple(m2)
    (ts_r, m_r), (ts_n, m_n) = out["ref"], out["new"]
    assert np.all(np.asarray(ts_r.updates) > 0) and np.all(np.asarray(ts_r.episodes) > 2)
    assert np.all(np.asarray(ts_r.target.copies) > 0)  # the target network was copied
    _assert_same_bits(m_r, m_n, "metrics")
    fields = list(ts_r.__dataclass_fields__)
    _assert_same_bits([getattr(ts_r, f) for f in fields], [getattr(ts_n, f) for f in fields],
                      "state")


SMALL = TrainConfig.from_settings(total_steps=240, chunk_steps=60, buffer_size=480, batch_size=8,
                                  hidden=(8,), learning_starts=100_000, num_eval_layouts=2)
TABLES = 4


@pytest.fixture(scope="module")
def env_and_params():
    # a short cap, so episodes end (truncations and auto-resets) inside the run
    return gdqn_jax.make(max_steps_in_episode=12)


def _table_slice(ts: TrainState, k: int, one: TrainState) -> TrainState:
    """Table k of a many-tables state as a one-table state (the one-table run's fresh buffer)."""
    pick = lambda x: x[k]
    return one.replace(learner=ts.learner, tables=jax.tree.map(pick, ts.tables), key=ts.key[k])


@pytest.mark.integration
@pytest.mark.same_bits
def test_table_k_of_n_stores_what_a_one_table_run_stores(env_and_params):
    env, params = env_and_params
    # constant epsilon (the ramp counts every table's steps), teacher and OU noise both on
    hp = make_hparams("gdqn", epsilon_warmup=0, epsilon_end=0.3, eps_p=0.5, ou_sigma=5.0)
    many = make_train(SMALL.with_settings(num_envs=TABLES), env, params)
    one = make_train(SMALL, env, params)
    ts = jax.jit(many.init)(jax.random.key(7), hp)
    assert ts.obs.shape == (TABLES, 8) and ts.key.shape == (TABLES,)
    # the tables start on different layouts, so the check below compares distinct streams
    assert len({tuple(np.asarray(o)) for o in ts.obs}) == TABLES
    # one-table steps; the many-tables chunk is chunk_steps / N steps
    steps = SMALL.loop.chunk_steps
    many_cfg = SMALL.with_settings(num_envs=TABLES, chunk_steps=steps * TABLES)
    ts_many, m_many = jax.jit(make_train(many_cfg, env, params).run_chunk)(ts, hp)
    assert int(ts_many.env_steps) == steps * TABLES and int(ts_many.updates) == 0
    rows = np.asarray(ts_many.buffer.rows)
    run_one = jax.jit(one.run_chunk)
    fresh = jax.jit(one.init)(jax.random.key(0), hp)  # only its fresh buffer is kept
    ends = 0
    for k in range(TABLES):
        solo = _table_slice(ts, k, fresh)
        solo, m_solo = run_one(solo, hp)
        solo_rows = np.asarray(solo.buffer.rows)[:steps]
        np.testing.assert_array_equal(rows[k::TABLES][:steps], solo_rows)
        assert int(solo.episodes) >= 1  # episodes ended, so resets were compared too
        ends += int(solo.episodes)
        np.testing.assert_array_equal(np.asarray(ts_many.obs[k]), np.asarray(solo.obs))
    assert int(ts_many.episodes) == ends  # the episode counter sums over the tables
    assert int(m_many.episodes) == ends


TWO_TABLES = SMALL.with_settings(num_envs=2, updates_per_step=3, n_step=4,
                                 learning_starts=20, chunk_steps=60, total_steps=60)
TWO_TABLES_HP = make_hparams("gdqn", target_first=7, target_growth=1.0, eps_p=0.5)


@pytest.fixture(scope="module")
def two_tables():
    """One chunk of 2 tables with 3 updates per step and 4-step targets, learning from env
    step 20: the run the update count and the n-step targets are both checked on (one program
    rather than one per option). A 20-step cap and half the episodes guided: from key 0 the
    buffer holds a terminal (a strike, table 0's step 17) and a truncation (table 1's step
    20)."""
    env, params = gdqn_jax.make(max_steps_in_episode=20)
    trainer = make_train(TWO_TABLES, env, params)
    ts0 = trainer.init(jax.random.key(0), TWO_TABLES_HP)
    ts, m = jax.jit(trainer.run_chunk)(ts0, TWO_TABLES_HP)
    return ts0, ts, m


def test_updates_per_step_counts_every_gradient_step(two_tables):
    _, ts, _ = two_tables
    # 30 scan steps of 2 tables; learning from env step 20, i.e. from scan step 10 on: 21 steps
    assert int(ts.env_steps) == 60
    assert int(ts.updates) == 21 * 3
    # a fixed period of 7 updates, counted update by update: copies at 7, 14, ..., 63
    assert int(ts.target.copies) == 63 // 7


def test_n_step_return_by_hand():
    g = jnp.float32(0.9)
    r = jnp.array([1.0, 2.0, 4.0], jnp.float32)
    no = jnp.zeros(3, bool)
    # no episode end: G = 1 + 0.9 * 2 + 0.81 * 4, bootstrap from step 2 with 0.9^3
    ret, disc, last = losses.n_step_return(r, no, no, g)
    np.testing.assert_allclose([float(ret), float(disc)], [1 + 1.8 + 3.24, 0.729], rtol=1e-6)
    assert int(last) == 2
    # a terminal at step 1: G = 1 + 0.9 * 2, no bootstrap; step 2 (the next episode) is ignored
    term = jnp.array([False, True, False])
    ret, disc, last = losses.n_step_return(r, term, term, g)
    np.testing.assert_allclose([float(ret), float(disc)], [2.8, 0.0], rtol=1e-6)
    assert int(last) == 1
    # a truncation at step 1: the same G, bootstrapped from step 1's true final obs with 0.9^2
    trunc = jnp.array([False, True, False])
    ret, disc, last = losses.n_step_return(r, no, trunc, g)
    np.testing.assert_allclose([float(ret), float(disc)], [2.8, 0.81], rtol=1e-6)
    assert int(last) == 1
    # an end at the first step: the one-step target r_0 + 0 (terminal) or r_0 + 0.9 Q (cut)
    first = jnp.array([True, False, False])
    assert [float(x) for x in losses.n_step_return(r, first, first, g)[:2]] == [1.0, 0.0]
    np.testing.assert_allclose(float(losses.n_step_return(r, no, first, g)[1]), 0.9, rtol=1e-6)
    # n = 1 is the paper's one-step target
    one = losses.n_step_return(r[:1], no[:1], no[:1], g)
    np.testing.assert_allclose([float(one[0]), float(one[1])], [1.0, 0.9], rtol=1e-6)


def test_windows_are_one_tables_consecutive_rows_and_stop_at_the_newest():
    stride, cap, n = 2, 10, 3
    buf = replay.make_replay(cap, 8)
    example = replay.Transition(obs=jnp.zeros(1), action=jnp.int32(0), reward=jnp.float32(0),
                                next_obs=jnp.zeros(1), terminated=jnp.bool_(False),
                                done=jnp.bool_(False))
    state = buf.init(example)
    # 7 steps of 2 tables: reward = 10 * step + table; the ring (10 slots) keeps steps 2..6
    for t in range(7):
        items = jax.tree.map(lambda x: jnp.stack([x, x]), example).replace(
            reward=jnp.array([10.0 * t, 10.0 * t + 1]))
        state = buf.add_batch(state, items)
    keys = jax.random.split(jax.random.key(0), 32)
    win = np.concatenate([np.asarray(buf.sample_windows(state, k, n, stride).reward)
                          for k in keys])
    step, table = win // 10, win % 10
    assert np.all(table == table[:, :1])  # one table per window
    np.testing.assert_array_equal(step, step[:, :1] + np.arange(n))  # consecutive steps
    assert step.min() == 2 and step.max() == 6  # only kept rows, never past the newest
    assert set(step[:, 0]) == {2, 3, 4}  # every start that has n - 1 successors, only those
    assert set(table[:, 0]) == {0, 1}


def test_n_step_targets_of_the_trainers_windows_by_hand(two_tables):
    """The n-step targets as the trainer builds them (its n_step_batch: windows of one table's
    transitions, `buffer.sample_windows(buf, key, n_step, num_envs)`, then
    `losses.n_step_return`) on the buffer its chunk filled, against a plain loop over that
    buffer's rows: a table's next transition sits num_envs rows on, and the window is cut at
    the first episode end, a terminal without a bootstrap, a truncation bootstrapped from its
    true final observation."""
    ts0, ts, m = two_tables
    cfg, hp = TWO_TABLES, TWO_TABLES_HP
    n, stride, gamma = cfg.replay.n_step, cfg.loop.num_envs, float(hp.discount)
    assert ts0.buffer.layout.width == 8 + 1 + 1 + 8 + 1 + 1  # the done flag is stored
    assert int(ts.updates) == (30 - 9) * 3 and np.isfinite(float(m.loss)) and float(m.loss) > 0
    buf = replay.make_replay(cfg.replay.buffer_size,
                             256)  # the trainer's replay, more windows a draw

    @jax.jit
    def targets(state, key):
        win = buf.sample_windows(state, key, n, stride)
        g, disc, last = jax.vmap(losses.n_step_return, in_axes=(0, 0, 0, None))(
            win.reward, win.terminated, win.done, hp.discount)
        return win, g, disc, win.next_obs[jnp.arange(g.shape[0]), last]

    win, g, disc, boot = (jax.tree.map(np.asarray, x) for x in targets(
        ts.buffer, jax.random.key(0)))
    size = int(ts.buffer.size)
    data = jax.tree.map(lambda x: np.asarray(x)[:size], ts.buffer.data)
    assert size == 60 and data.terminated.any() and (data.done & ~data.terminated).any()
    seen = {"terminal": 0, "truncation": 0}
    for b in range(g.shape[0]):
        # the window's first row, found in the buffer by its observation
        (i,) = np.flatnonzero(np.all(data.obs == win.obs[b, 0], axis=1))
        rows = i + stride * np.arange(n)
        assert rows[-1] < size  # only written rows
        np.testing.assert_array_equal(win.reward[b], data.reward[rows])
        np.testing.assert_array_equal(win.done[b], data.done[rows])
        ret, steps = 0.0, n
        for k, row in enumerate(rows):
            ret += gamma ** k * float(data.reward[row])
            if data.done[row]:
                steps = k + 1
                if k < n - 1:  # a cut inside the window: the next row starts a new episode
                    seen["terminal" if data.terminated[row] else "truncation"] += 1
                    assert not np.array_equal(data.next_obs[row], data.obs[rows[k + 1]])
                break
            if k < n - 1:  # the same episode goes on in the table's next row
                np.testing.assert_array_equal(data.next_obs[row], data.obs[rows[k + 1]])
        end = rows[steps - 1]
        want_disc = 0.0 if data.terminated[end] else gamma ** steps
        np.testing.assert_allclose(g[b], ret, rtol=1e-5, atol=1e-4, err_msg=f"window {b}")
        np.testing.assert_allclose(disc[b], want_disc, rtol=1e-5, atol=0, err_msg=f"window {b}")
        np.testing.assert_array_equal(boot[b], data.next_obs[end])
    # both cut rules were exercised, by windows whose end falls before their last row
    assert seen["terminal"] > 0 and seen["truncation"] > 0, seen


@pytest.mark.parametrize("flag, name", [
    ("num_envs=0", "loop.num_envs"), ("n_step=0", "replay.n_step"),
    ("updates_per_step=0", "loop.updates_per_step"),
    ("num_envs=7", "loop.chunk_steps"), ("teacher=nobody", "guidance.teacher"),
])
def test_bad_table_settings_exit_2_naming_them(tmp_path, capsys, flag, name):
    out = tmp_path / "run"
    assert cli.main(["train", "--set", flag, "--out", str(out), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert f"TrainConfig.{name} =" in err
    assert not out.exists()


def test_an_unknown_option_set_exits_2_and_the_authors_set_resolves(tmp_path, capsys):
    assert cli.main(["train", "--hparams", "nobody", "--out", str(tmp_path / "x")]) == 2
    assert "--hparams 'nobody': unknown option set" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()
    args = cli.build_parser().parse_args(["train", "--hparams", "authors",
                                          "--set", "learning_rate=1e-4"])
    spec = cli.spec_from_args(args)
    assert spec.points == [dict(discount=0.999, learning_rate=1e-4, target_first=10.0,
                                target_growth=1.2, target_grow_every=2.0, ou_theta=0.5,
                                ou_sigma=15.0, ou_dt=0.05, ou_repel=1.0)]
    loop = spec.config.loop
    assert loop.target_unit == "episodes" and loop.learning_starts_episodes == 5
    assert dict(spec.config.env_overrides) == {"max_steps_in_episode": 300.0}
    assert spec.oracle is not None  # a longer cap keeps the preset's oracle
    assert spec.option_set == "authors"


def test_oracle_guided_episodes_replay_the_shipped_plans(env_and_params):
    from gdqn_jax.oracle.results import shipped_oracle_plans

    env, _ = env_and_params
    params = env.default_params  # the full 150-step cap: the plans take 54-59 steps
    best = sorted(e["best_return"] for e in shipped_oracle_plans("paper").values())
    cfg = SMALL.with_settings(teacher="oracle", chunk_steps=600, total_steps=600,
                              buffer_size=600)
    trainer = make_train(cfg, env, params, oracle_plans=shipped_oracle_plans("paper"))
    hp = make_hparams("gdqn", eps_p=1.0)
    ts, m = jax.jit(trainer.run_chunk)(trainer.init(jax.random.key(3), hp), hp)
    assert int(m.episodes) >= 9  # 600 steps of 54-59-step episodes
    assert float(m.train_goal_rate) == 1.0  # every guided episode is the oracle's goal
    assert best[0] - 1e-3 <= float(m.train_return) <= best[-1] + 1e-3
    assert 0 <= int(ts.plan) < 3


def test_large_margin_loss_by_hand():
    q = jnp.array([1.0, 5.0, 3.0])
    # the teacher's action 2: max(1 + 10, 5 + 10, 3 + 0) - 3 = 12
    assert float(losses.large_margin_loss(q, jnp.int32(2), jnp.float32(10.0))) == 12.0
    # the teacher's action already best by more than the margin: zero
    q = jnp.array([1.0, 20.0, 3.0])
    assert float(losses.large_margin_loss(q, jnp.int32(1), jnp.float32(10.0))) == 0.0
    # a margin of 0: the plain gap to the best action
    assert float(losses.large_margin_loss(q, jnp.int32(0), jnp.float32(0.0))) == 19.0


@pytest.mark.integration
@pytest.mark.same_bits
def test_imitation_stores_the_guided_flag_and_only_it_changes_the_loss(env_and_params):
    env, params = env_and_params
    hp = make_hparams("gdqn", eps_p=0.5)
    base = SMALL.with_settings(learning_starts=40)
    plain = make_train(base, env, params)
    imit = make_train(base.with_settings(imitation=True), env, params)
    ts_p = plain.init(jax.random.key(4), hp)
    ts_i = imit.init(jax.random.key(4), hp)
    assert ts_i.buffer.layout.width == ts_p.buffer.layout.width + 1
    ts_p, m_p = jax.jit(plain.run_chunk)(ts_p, hp)
    ts_i, m_i = jax.jit(imit.run_chunk)(ts_i, hp)
    guided = np.asarray(ts_i.buffer.data.guided[:60])
    assert guided.any() and not guided.all()  # both kinds of episode were stored
    # the same transitions up to the first update, then the extra loss term moves the params
    np.testing.assert_array_equal(np.asarray(ts_p.buffer.rows[:40]),
                                  np.asarray(ts_i.buffer.rows[:40, :-1]))
    zero = make_hparams("gdqn", eps_p=0.5, demo_weight=0.0)
    ts_z, m_z = jax.jit(imit.run_chunk)(imit.init(jax.random.key(4), zero), zero)
    assert float(m_z.loss) == float(m_p.loss)  # lambda = 0 is the plain loss
    assert float(m_i.loss) != float(m_p.loss)

