"""The run: every part in turn, the report, the command line and the worker's entry point."""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from typing import Any

from gdqn_jax.bench.common import (
    INSTALL_HINT,
    PARTS,
    QUICK,
    TARGETS,
    BenchConfig,
    fmt_rate,
    load_average,
    machine,
    package_versions,
)
from gdqn_jax.bench.env import bench_env
from gdqn_jax.bench.peers import bench_peers, run_sb3
from gdqn_jax.bench.report import compute_ratios, summary, targets_met
from gdqn_jax.bench.sweep import bench_sweep, worker_spin, worker_sweep
from gdqn_jax.bench.trainer import fmt_tables, run_single, worker_single
from gdqn_jax.bench.workers import RESULT_PREFIX
from gdqn_jax.runs import write_json


def check_parts(parts) -> tuple[str, ...]:
    parts = tuple(parts)
    unknown = sorted(set(parts) - set(PARTS))
    if unknown:
        raise ValueError(f"unknown benchmark part(s) {unknown}; choose from {list(PARTS)}")
    return parts


def _one_seed(cfg: BenchConfig, parts, figures: dict, log) -> None:
    """The ceiling, the trainer and the tables, in worker processes: the default threading (what
    `gdqn-jax train` applies to one seed), then beside it the process pinned to one core and,
    with extras, XLA's own threading. The ceiling and the trainer of one threading share a
    process."""
    pair = [k for k in ("ceiling", "trainer") if k in parts]
    kinds = pair + (["trainer_vmap"] if cfg.extras and "trainer" in parts else []) + (
        ["tables"] if "tables" in parts else [])
    if not kinds:
        return
    log("one seed, default threading (as `gdqn-jax train` lays out one seed)")
    res = run_single(cfg, "default", kinds)
    figures.update(res)
    log(f"  threading: {res[kinds[0]].get('threading_applied', '?')}")
    if "ceiling" in res:
        log(f"  bare update: {fmt_rate(res['ceiling'], 'updates_per_second', 'updates/s')}")
    if "trainer" in res:
        log(f"  trainer: {fmt_rate(res['trainer'])}")
    if "trainer_vmap" in res:  # not in the ratios: what a vmap of a batch of one would cost
        log(f"  trainer, jit(vmap(run_chunk)) over a batch of one: "
            f"{fmt_rate(res['trainer_vmap'])}")
    if "tables" in res:
        t = res["tables"]
        if t.get("status", "ok") != "ok":
            log(f"  tables: {fmt_tables(t)}")
        for r in t.get("rows", []):
            log(f"  {r['num_envs']} tables: {fmt_tables(r)}")
    for threading, key, wanted in (("pinned", "pinned", cfg.pinned),
                                   ("xla", "xla_threads", cfg.extras)):
        if not (pair and wanted):
            continue
        log(f"one seed, {threading} threading")
        res = run_single(cfg, threading, pair)
        figures[key] = res
        log(f"  threading: {res[pair[0]].get('threading_applied', 'XLA threads')}")
        if "ceiling" in res:
            log(f"  bare update: {fmt_rate(res['ceiling'], 'updates_per_second', 'updates/s')}")
        if "trainer" in res:
            log(f"  trainer: {fmt_rate(res['trainer'])}")


def run_bench(cfg: BenchConfig, parts=PARTS, sb3: bool | None = None, log=print) -> dict:
    """Every measurement in `parts`, one after another (the one-seed figures, the SB3 peer and
    the sweep layouts in worker processes), and the ratios."""
    parts = check_parts(parts)
    cfg.validate()
    report: dict[str, Any] = {
        "machine": machine(), "versions": package_versions(), "config": cfg.to_json(),
        "load_average_start": load_average(), "figures": {},
    }
    figures = report["figures"]
    t0 = time.perf_counter()
    if "env" in parts:
        log("env stepping")
        figures["env"] = bench_env(cfg, log)
    _one_seed(cfg, parts, figures, log)
    if "peers" in parts:
        log("peers")
        figures["peers"] = bench_peers(cfg, sb3, log)
    if "sweep" in parts:
        log("sweep scaling")
        figures["sweep"] = bench_sweep(cfg, log)
    report["load_average_end"] = load_average()
    report["total_seconds"] = time.perf_counter() - t0
    report["ratios"] = compute_ratios(figures)
    report["targets"] = TARGETS
    report["targets_met"] = targets_met(report["ratios"])
    return report


def _worker_main(job: dict) -> int:
    cfg = BenchConfig.from_json(job["cfg"])
    emit = lambda r: print(RESULT_PREFIX + json.dumps(r), flush=True)
    note = {"threading": job.get("threading"),
            "threading_applied": job.get("threading_applied", "unchanged")}
    if job["kind"] == "sb3":
        for threads in job["threads"]:
            emit(run_sb3(cfg, int(threads)))
    elif job["kind"] == "single":
        worker_single(cfg, job["kinds"], emit, note)
    elif job["kind"] == "sweep":
        worker_sweep(cfg, job["seeds"], int(job["devices"]), bool(job["sync"]), emit,
                      bool(job.get("runner_layout", False)),
                      note if job.get("threading") else None)
    elif job["kind"] == "spin":
        worker_spin(cfg, int(job["iterations"]), emit)
    else:
        raise ValueError(f"unknown worker kind {job['kind']!r}")
    return 0


def parse_settings(pairs: list[str]) -> dict:
    """`--set NAME=VALUE` pairs as BenchConfig overrides (a comma list for a tuple setting).
    ValueError naming an unknown setting or a value of the wrong kind."""
    fields = {f.name: f for f in dataclasses.fields(BenchConfig)}
    plain = BenchConfig()
    out = {}
    for pair in pairs:
        name, sep, text = pair.partition("=")
        name = name.strip()
        if not sep or name not in fields:
            raise ValueError(f"unknown bench setting {name!r} in --set {pair!r}; choose from "
                             f"{sorted(fields)}")
        default = getattr(plain, name)
        try:
            if isinstance(default, tuple):
                value = tuple(int(x) for x in text.split(",") if x.strip())
            elif isinstance(default, bool):
                if text.strip().lower() not in ("0", "1", "true", "false"):
                    raise ValueError(text)
                value = text.strip().lower() in ("1", "true")
            else:
                value = type(default)(text)
        except ValueError:
            raise ValueError(f"bench setting {name} = {text!r}: not a "
                             f"{type(default).__name__}") from None
        out[name] = value
    return out


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="gdqn-jax bench",
                                description="Speed benchmarks, measured side by side in one run.")
    p.add_argument("--out", default=None, metavar="FILE.json", help="write the report here")
    p.add_argument("--quick", action="store_true", help="shorter timings, fewer sweep layouts")
    p.add_argument("--only", default=",".join(PARTS),
                   help=f"comma list of parts to run (default all: {','.join(PARTS)})")
    p.add_argument("--sweep-cores", type=int, default=None,
                   help="cores for the sweep layouts (default 2, or fewer if fewer are usable)")
    p.add_argument("--set", action="append", default=[], metavar="NAME=VALUE",
                   help="a BenchConfig setting (a comma list for a list), after --quick")
    p.add_argument("--worker", default=None, help=argparse.SUPPRESS)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    if args.worker is not None:
        return _worker_main(json.loads(args.worker))
    parts = check_parts(p.strip() for p in args.only.split(",") if p.strip())
    overrides = dict(QUICK) if args.quick else {}
    if args.sweep_cores is not None:
        if args.sweep_cores < 1:
            raise ValueError(f"--sweep-cores {args.sweep_cores}: must be at least 1")
        overrides["sweep_cores"] = args.sweep_cores
    overrides.update(parse_settings(args.set))
    cfg = BenchConfig(**overrides).validate()
    report = run_bench(cfg, parts)
    report["command"] = "gdqn-jax bench " + " ".join(sys.argv[1:] if argv is None else argv)
    print(summary(report))
    if report["figures"].get("peers", {}).get("sb3", {}).get("status") == "not installed":
        print(f"SB3 DQN was not measured: {INSTALL_HINT}")
    if args.out:
        write_json(args.out, report)
        print(f"wrote {args.out}")
    return 0
