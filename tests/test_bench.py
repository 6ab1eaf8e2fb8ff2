"""The benchmark's logic: the ratios come from the figures of the same run, failed or missing
figures give null ratios, the sweep's best layout is a multi-seed one, and every timed call did
the work it is credited with. Never an assertion on wall time."""

from __future__ import annotations

import pytest

from gdqn_jax import bench, cli

TINY = bench.BenchConfig(
    hidden=(8,), batch_size=8, buffer_size=256, repeats=2, env_batches=(1, 4),
    env_step_budget=40, env_max_steps=20, env_min_steps=5, gym_steps=10, update_steps=20,
    train_steps=20, learning_starts=8, peer_learning_starts=10, peer_warmup=15, peer_steps=10,
    target_period=5, sweep_seeds=(1, 2), sweep_seed_steps=40, sweep_min_chunk=10,
    process_seeds=(1,), worker_timeout=300.0, extras=False,
)


def _figures(**over):
    figures = {
        "env": {"gym": {"env_steps_per_second": 2_000.0},
                "vmapped": [{"layouts": 1, "env_steps_per_second": 1e5},
                            {"layouts": 64, "env_steps_per_second": 4e6},
                            {"layouts": 1024, "status": "failed", "error": "oom"}]},
        "ceiling": {"updates_per_second": 5_000.0},
        "trainer": {"env_steps_per_second": 4_500.0},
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
    met = bench.targets_met(r)
    assert met == {"train_over_ceiling": True, "train_over_sb3": True,
                   "train_over_python_loop": True, "sweep_2core_over_1core": True,
                   "env_vmapped_over_gym": True}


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


def test_a_tiny_run_reports_ratios_from_its_own_figures():
    report = bench.run_bench(TINY, parts=("ceiling", "trainer", "peers"), sb3=False,
                             log=lambda *_: None)
    f = report["figures"]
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


def test_a_pinned_sweep_worker_reports_the_steps_it_ran():
    cores = bench.usable_cores()[:1]
    job = {"kind": "sweep", "cfg": TINY.to_json(), "seeds": [2], "devices": 1, "sync": False}
    (r,) = bench.run_worker(job, TINY, cores)
    assert r.get("status", "ok") == "ok", r
    chunk = bench.sweep_chunk(TINY, 2)
    assert (r["seeds"], r["chunk_steps"]) == (2, chunk)
    assert r["call_steps"] == 2 * chunk and len(r["windows"]) == TINY.repeats
    assert r["env_steps_per_second"] == pytest.approx(2 * chunk / r["seconds"])


def test_a_failing_worker_is_recorded_not_raised():
    job = {"kind": "no-such-kind", "cfg": TINY.to_json()}
    (r,) = bench.run_worker(job, TINY)
    assert r["status"] == "failed" and "no-such-kind" in r["error"]


def test_cli_rejects_an_unknown_part(capsys):
    assert cli.main(["bench", "--only", "env,warp-drive"]) == cli.EXIT_USAGE
    assert "warp-drive" in capsys.readouterr().err
