"""The benchmark's logic: the ratios come from the figures of the same run, failed or missing
figures give null ratios, the sweep's best layout is a multi-seed one, and every timed call did
the work it is credited with. Never an assertion on wall time."""

from __future__ import annotations

import dataclasses

import pytest

from gdqn_jax import bench, cli

TINY = bench.BenchConfig(
    hidden=(8,), batch_size=8, buffer_size=256, repeats=2, env_batches=(1, 4),
    env_step_budget=40, env_max_steps=20, env_min_steps=5, gym_steps=10, update_steps=20,
    train_steps=20, learning_starts=8, peer_learning_starts=10, peer_warmup=15, peer_steps=10,
    target_period=5, sweep_seeds=(1, 2), sweep_seed_steps=40, sweep_min_chunk=10,
    process_seeds=(1,), worker_timeout=300.0, extras=False, tables_envs=(1, 4),
    tables_env_step_budget=40, tables_min_scan_steps=5, tables_max_scan_steps=20,
)


def _figures(**over):
    figures = {
        "env": {"gym": {"env_steps_per_second": 2_000.0},
                "vmapped": [{"layouts": 1, "env_steps_per_second": 1e5},
                            {"layouts": 64, "env_steps_per_second": 4e6},
                            {"layouts": 1024, "status": "failed", "error": "oom"}]},
        "ceiling": {"updates_per_second": 5_000.0},
        "trainer": {"env_steps_per_second": 4_500.0},
        "pinned": {"ceiling": {"updates_per_second": 6_000.0},
                   "trainer": {"env_steps_per_second": 5_400.0}},
        "tables": {"rows": [{"num_envs": 1, "env_steps_per_second": 4_000.0},
                            {"num_envs": 4, "env_steps_per_second": 15_000.0},
                            {"num_envs": 32, "env_steps_per_second": 100_000.0},
                            {"num_envs": 256, "status": "failed", "error": "oom"}]},
        "peers": {"sb3": {"status": "ok", "env_steps_per_second": 300.0},
                  "python_loop": {"status": "ok", "env_steps_per_second": 900.0},
                  "python_loop_pure_env": {"status": "ok", "env_steps_per_second": 1_500.0}},
        "sweep": {
            "one_seed_one_core": {"seeds": 1, "env_steps_per_second": 5_000.0},
            "vmap": [{"seeds": 1, "devices": 1, "env_steps_per_second": 20_000.0},  # one seed
                     {"seeds": 2, "devices": 1, "env_steps_per_second": 6_000.0}],
            "sharded": [{"seeds": 2, "devices": 2, "env_steps_per_second": 7_000.0}],
            "processes": [{"status": "ok", "processes": 2, "seeds_per_process": 1, "seeds": 2,
                           "env_steps_per_second": 9_500.0},
                          {"status": "failed", "seeds_per_process": 4, "error": "x"}],
            "default": [{"seeds": 2, "devices": 1, "env_steps_per_second": 8_500.0},
                        {"seeds": 8, "status": "failed", "error": "x"}],
        },
    }
    figures.update(over)
    figures["sweep"]["best"] = bench.best_sweep_layout(figures["sweep"])
    return figures


def test_ratios_are_the_quotients_of_the_figures():
    r = bench.compute_ratios(_figures())
    assert r["train_over_ceiling"] == pytest.approx(4_500 / 5_000)
    assert r["train_over_sb3"] == pytest.approx(4_500 / 300)
    assert r["train_over_python_loop"] == pytest.approx(4_500 / 900)
    assert r["train_over_python_loop_pure_env"] == pytest.approx(4_500 / 1_500)
    # the best of the multi-seed layouts (two pinned processes), not the one-seed vmap row
    assert r["sweep_2core_over_1core"] == pytest.approx(9_500 / 5_000)
    # the best vmapped batch that did not fail
    assert r["env_vmapped_over_gym"] == pytest.approx(4e6 / 2_000)
    # 32 tables over one table of the same tables part, and over SB3
    assert r["tables32_over_train1"] == pytest.approx(100_000 / 4_000)
    assert r["tables32_over_sb3"] == pytest.approx(100_000 / 300)
    # the pinned process's own pair, and the default path over the pinned one
    assert r["train_over_ceiling_pinned"] == pytest.approx(5_400 / 6_000)
    assert r["train_default_over_pinned"] == pytest.approx(4_500 / 5_400)
    # the best default-threading run of 2 or more seeds over one seed on one core
    assert r["sweep_default_over_1core"] == pytest.approx(8_500 / 5_000)
    met = bench.targets_met(r)
    assert met == {"train_over_ceiling": True, "train_over_sb3": True,
                   "train_over_python_loop": True, "tables32_over_train1": True,
                   "tables32_over_sb3": True, "sweep_2core_over_1core": True,
                   "env_vmapped_over_gym": True}
    # 25 >= 20 and 333 >= 200 above; a slower 32-table row misses both
    slow = _figures()
    slow["tables"]["rows"][2]["env_steps_per_second"] = 50_000.0
    met = bench.targets_met(bench.compute_ratios(slow))
    assert met["tables32_over_train1"] is False and met["tables32_over_sb3"] is False


def test_tables_ratios_are_null_without_their_rows():
    figures = _figures()
    figures["tables"]["rows"] = [r for r in figures["tables"]["rows"] if r["num_envs"] != 32]
    r = bench.compute_ratios(figures)
    assert r["tables32_over_train1"] is None and r["tables32_over_sb3"] is None
    figures["tables"] = {"status": "failed", "error": "x"}
    assert bench.compute_ratios(figures)["tables32_over_train1"] is None


def test_tables_chunks_are_multiples_of_n_and_pass_learning_starts():
    cfg = bench.BenchConfig()
    for n in (1, 4, 16, 32, 64, 256):
        scan = bench.tables_scan_steps(cfg, n)
        assert cfg.tables_min_scan_steps <= scan <= cfg.tables_max_scan_steps
        assert bench.tables_buffer(cfg, n) % n == 0
        assert 0 <= cfg.buffer_size - bench.tables_buffer(cfg, n) < n
        # the config the part builds validates: chunk and buffer multiples of N
        bench.train_config(cfg, scan * n, num_envs=n, buffer_size=bench.tables_buffer(cfg, n))
    # a small N gets enough scan steps to pass learning_starts in the warm-up call
    tiny = bench.BenchConfig(tables_env_step_budget=10, tables_min_scan_steps=5,
                             tables_max_scan_steps=5, learning_starts=1_000)
    assert bench.tables_scan_steps(tiny, 1) == 1_000
    assert bench.tables_scan_steps(tiny, 256) == 5


def test_the_tables_part_reports_every_n_with_its_work():
    cfg = dataclasses.replace(TINY, tables_envs=(4,), buffer_size=254)  # one compile
    t = bench.bench_tables(cfg)
    assert [r["num_envs"] for r in t["rows"]] == list(cfg.tables_envs)
    for r in t["rows"]:
        n, scan = r["num_envs"], r["scan_steps"]
        assert scan == bench.tables_scan_steps(cfg, n) and r["chunk_steps"] == scan * n
        assert r["buffer_size"] == 252 and r["updates_per_step"] == 1  # a multiple of N
        calls = 1 + cfg.repeats  # the warm-up and the timed calls
        assert r["env_steps_after"] == calls * scan * n
        # one update per scan step from the step whose env steps reach learning_starts on
        assert r["updates_after"] == calls * scan - (-(-cfg.learning_starts // n) - 1)
        assert r["env_steps_per_second"] == pytest.approx(scan * n / r["seconds"])
        assert r["updates_per_second"] == pytest.approx(scan / r["seconds"])
    assert bench.tables_row(t, 4)["num_envs"] == 4 and bench.tables_row(t, 1) is None


def test_best_sweep_layout_names_the_winner_and_skips_single_seeds_and_failures():
    best = bench.best_sweep_layout(_figures()["sweep"])
    assert best == {"layout": "2 pinned processes x 1 seeds", "seeds": 2,
                    "env_steps_per_second": 9_500.0}
    sweep = {"vmap": [{"seeds": 1, "env_steps_per_second": 9e9}],
             "processes": [{"status": "failed", "seeds": 2, "env_steps_per_second": 9e9}]}
    assert bench.best_sweep_layout(sweep) is None


def test_missing_peer_and_missing_parts_give_null_ratios():
    figures = _figures()
    figures["peers"]["sb3"] = {"status": "not installed", "message": bench.INSTALL_HINT}
    del figures["env"]
    r = bench.compute_ratios(figures)
    assert r["train_over_sb3"] is None and r["env_vmapped_over_gym"] is None
    assert r["train_over_python_loop"] == pytest.approx(5.0)
    assert bench.targets_met(r)["train_over_sb3"] is None
    assert set(bench.compute_ratios({})) >= set(bench.TARGETS)
    assert all(v is None for v in bench.compute_ratios({}).values())


def test_side_by_side_processes_are_credited_over_their_common_span():
    # two timed calls, each started in both processes at once; the second is the faster
    rs = [{"windows": [[10.0, 12.0], [20.0, 21.0]], "call_steps": 1_000,
           "env_steps_per_second": 1_000.0},
          {"windows": [[10.5, 13.0], [20.0, 21.5]], "call_steps": 1_000,
           "env_steps_per_second": 800.0}]
    c = bench.combine_processes(1, rs)
    assert c["all_env_steps_per_second"] == pytest.approx([2_000 / 3.0, 2_000 / 1.5])
    assert c["env_steps_per_second"] == pytest.approx(2_000 / 1.5)
    assert c["span_seconds"] == pytest.approx(1.5)
    assert c["seeds"] == 2 and c["sum_of_process_rates"] == pytest.approx(1_800.0)


def test_env_steps_per_call_share_one_budget_within_bounds():
    cfg = bench.BenchConfig()
    steps = [bench.env_steps_for(cfg, b) for b in cfg.env_batches]
    assert steps == [2_000, 2_000, 1_953, 122, 30]  # 2M / layouts, clipped to [20, 2000]


def test_config_round_trips_through_json():
    assert bench.BenchConfig.from_json(TINY.to_json()) == TINY
    quick = bench.BenchConfig(**bench.QUICK)
    assert quick.hidden == (100, 100, 40) and quick.batch_size == 64
    assert quick.buffer_size == 200_000


@pytest.mark.integration
def test_a_tiny_run_reports_ratios_from_its_own_figures():
    report = bench.run_bench(TINY, parts=("ceiling", "trainer", "peers"), sb3=False,
                             log=lambda *_: None)
    f = report["figures"]
    # the ceiling and the trainer ran in one default-threading worker, then in a pinned one
    for part in ("ceiling", "trainer"):
        assert f[part]["threading"] == "default", f[part]
        assert f["pinned"][part]["threading"] == "pinned", f["pinned"][part]
        assert f["pinned"][part]["affinity"] == bench.usable_cores()[:1]
    assert "tables" not in f and "xla_threads" not in f  # not asked for; extras were off
    assert report["ratios"] == bench.compute_ratios(f)
    assert report["ratios"]["train_over_python_loop_pure_env"] is None  # extras were off
    assert report["ratios"]["train_over_ceiling"] == pytest.approx(
        f["trainer"]["env_steps_per_second"] / f["ceiling"]["updates_per_second"])
    assert report["ratios"]["env_vmapped_over_gym"] is None  # the env part did not run
    assert f["peers"]["sb3"]["status"] == "not installed"
    assert bench.INSTALL_HINT in f["peers"]["sb3"]["message"]
    assert report["ratios"]["train_over_sb3"] is None
    # the timed calls did the work they are credited with: the trainer's state advanced by one
    # chunk per call (the warm-up and `repeats` timed calls), at the stated sizes
    assert f["trainer"]["env_steps_after"] == (1 + TINY.repeats) * TINY.train_steps
    assert f["ceiling"]["updates"] == TINY.update_steps
    assert report["versions"]["jax"] != "not installed"
    assert report["machine"]["usable_cores"] >= 1


@pytest.mark.integration
def test_a_pinned_sweep_worker_reports_the_steps_it_ran():
    cores = bench.usable_cores()[:1]
    job = {"kind": "sweep", "cfg": TINY.to_json(), "seeds": [2], "devices": 1, "sync": False}
    (r,) = bench.run_worker(job, TINY, cores)
    assert r.get("status", "ok") == "ok", r
    chunk = bench.sweep_chunk(TINY, 2)
    assert (r["seeds"], r["chunk_steps"]) == (2, chunk)
    assert r["call_steps"] == 2 * chunk and len(r["windows"]) == TINY.repeats
    assert r["env_steps_per_second"] == pytest.approx(2 * chunk / r["seconds"])


@pytest.mark.integration
def test_a_failing_worker_is_recorded_not_raised():
    job = {"kind": "no-such-kind", "cfg": TINY.to_json()}
    (r,) = bench.run_worker(job, TINY)
    assert r["status"] == "failed" and "no-such-kind" in r["error"]


def test_cli_rejects_an_unknown_part(capsys):
    assert cli.main(["bench", "--only", "env,warp-drive"]) == cli.EXIT_USAGE
    assert "warp-drive" in capsys.readouterr().err


@pytest.mark.parametrize("flags, named", [
    (["--sweep-cores", "0"], "--sweep-cores"),
    (["--set", "warp_factor=9"], "warp_factor"),
    (["--set", "repeats=many"], "repeats"),
    (["--set", "repeats=0"], "repeats"),
    (["--set", "tables_envs=1,0"], "tables_envs"),
    (["--quick", "--set", "buffer_size=100000", "--set", "tables_envs=1,200000"],
     "tables_envs"),
])
def test_cli_rejects_a_bad_setting_naming_it(capsys, flags, named):
    assert cli.main(["bench", "--only", "env", *flags]) == cli.EXIT_USAGE
    assert named in capsys.readouterr().err


def test_settings_parse_to_the_config_kinds():
    over = bench.parse_settings(["tables_envs=1,32", "repeats=4", "extras=0",
                                 "worker_timeout=60"])
    assert over == {"tables_envs": (1, 32), "repeats": 4, "extras": False,
                    "worker_timeout": 60.0}
    assert bench.BenchConfig(**over).validate().tables_envs == (1, 32)
