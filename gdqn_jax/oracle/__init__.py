"""The model-based oracle: the best open-loop strike per layout, searched with the true simulator,
so that a learned policy's return can be read as a fraction of the best possible.

    data = gdqn_jax.oracle.plan_layouts(gdqn_jax.fixed_layouts("paper"), preset="paper")
    best = gdqn_jax.oracle.load_oracle("runs/oracle.json")       # name -> best_return
    gdqn_jax.oracle.optimality({"left": 540.0}, best)            # {"left": ..., "mean": ...}

`gdqn-jax oracle --layouts fixed|random --out FILE.json` calls `main`.
"""

from gdqn_jax.oracle.bound import Bound, strike_upper_bound
from gdqn_jax.oracle.planner import (
    NO_OP,
    Episode,
    OracleConfig,
    OraclePlan,
    episode,
    make_planner,
    teacher_plan,
)
from gdqn_jax.oracle.profile import plot_profile
from gdqn_jax.oracle.results import (
    Replay,
    best_returns,
    entries,
    layout_arrays,
    load_oracle,
    main,
    optimality,
    oracle_for_layouts,
    plan_layouts,
    random_layouts,
    read_oracle,
    replay,
    replay_returns,
    reseed,
    shipped_best_returns,
    shipped_oracle,
    shipped_oracle_plans,
    summary,
    write_json,
)

__all__ = [
    "NO_OP",
    "Bound",
    "Episode",
    "OracleConfig",
    "OraclePlan",
    "Replay",
    "best_returns",
    "entries",
    "episode",
    "layout_arrays",
    "load_oracle",
    "main",
    "make_planner",
    "optimality",
    "oracle_for_layouts",
    "plan_layouts",
    "plot_profile",
    "random_layouts",
    "read_oracle",
    "replay",
    "replay_returns",
    "reseed",
    "shipped_best_returns",
    "shipped_oracle",
    "shipped_oracle_plans",
    "strike_upper_bound",
    "summary",
    "teacher_plan",
    "write_json",
]
