"""The ratios of one run's figures, the targets they are held to, and the printed summary."""

from __future__ import annotations

from gdqn_jax.bench.common import TARGETS, is_ok
from gdqn_jax.bench.trainer import tables_row


def _get(d, *path):
    for p in path:
        if not isinstance(d, dict) or p not in d:
            return None
        d = d[p]
    return d


def _div(a, b):
    if a is None or b is None or not b:
        return None
    return a / b


def _sps(r) -> float | None:
    return r["env_steps_per_second"] if is_ok(r) else None


def compute_ratios(figures: dict) -> dict[str, float | None]:
    """The target ratios (`TARGETS`) from the figures of one run; None where a figure is
    missing."""
    trainer = _sps(figures.get("trainer"))
    vmapped = [r["env_steps_per_second"] for r in _get(figures, "env", "vmapped") or []
               if is_ok(r)]
    best = _get(figures, "sweep", "best")
    sb3 = _sps(_get(figures, "peers", "sb3"))
    tables = figures.get("tables")
    tables32 = _sps(tables_row(tables, 32))
    default = [r["env_steps_per_second"] for r in _get(figures, "sweep", "default") or []
               if is_ok(r) and r.get("seeds", 0) >= 2]
    return {
        # the trainer and the ceiling measured in the same (default-threading) process
        "train_over_ceiling": _div(trainer, _get(figures, "ceiling", "updates_per_second")),
        "train_over_sb3": _div(trainer, sb3),
        "train_over_python_loop": _div(trainer, _sps(_get(figures, "peers", "python_loop"))),
        "train_over_python_loop_pure_env": _div(
            trainer, _sps(_get(figures, "peers", "python_loop_pure_env"))),
        "tables32_over_train1": _div(tables32, _sps(tables_row(tables, 1))),
        "tables32_over_sb3": _div(tables32, sb3),
        "sweep_2core_over_1core": _div(best and best["env_steps_per_second"],
                                       _sps(_get(figures, "sweep", "one_seed_one_core"))),
        "env_vmapped_over_gym": _div(max(vmapped) if vmapped else None,
                                     _sps(_get(figures, "env", "gym"))),
        # not targets: the same comparison in a process pinned to one core, the default path
        # over the pinned one, `--num-seeds S` with no flags over one seed on one core, and the
        # cores this run really had (2.0 on an idle 2-core machine)
        "train_over_ceiling_pinned": _div(
            _sps(_get(figures, "pinned", "trainer")),
            _get(figures, "pinned", "ceiling", "updates_per_second")),
        "train_default_over_pinned": _div(trainer, _sps(_get(figures, "pinned", "trainer"))),
        "sweep_default_over_1core": _div(
            max(default, default=None), _sps(_get(figures, "sweep", "one_seed_one_core"))),
        "cpu_share_of_sweep_cores": _get(figures, "sweep", "capacity", "speedup"),
    }


def targets_met(ratios: dict) -> dict[str, bool | None]:
    return {k: None if ratios.get(k) is None else bool(ratios[k] >= t)
            for k, t in TARGETS.items()}


def summary(report: dict) -> str:
    m = report["machine"]
    lines = [f"machine: {m['cpu']} ({m['usable_cores']} usable cores, {m['backend']}); "
             f"load average {report['load_average_start']} -> {report['load_average_end']}",
             f"{'ratio':>32} {'value':>10} {'target':>8}"]
    for k, v in report["ratios"].items():
        t = TARGETS.get(k)
        value = "n/a" if v is None else f"{v:,.2f}"
        lines.append(f"{k:>32} {value:>10} {'' if t is None else f'>= {t:g}':>8}")
    return "\n".join(lines)
