"""Score trained strikers, and the aimed teacher alone, on the three layout sets of the learning
study: the validation set (settings are chosen on it), the evaluation set (results are reported
on it) and 256 layouts beyond both (scored against the teacher's return on the same layouts).

    python experiments/standalone_study.py RUN_DIR [RUN_DIR ...] --out results/study.json

- validation: the first 64 of 256 layouts drawn from seed 2025, against the shipped
  validation oracle (gdqn_jax/oracle/data/paper_validation.json);
- evaluation: the first 64 of the trainer's 256 evaluation layouts (seed 2024), against the
  shipped evaluation oracle (paper_eval.json, the `optimality_random` of metrics.csv), and the
  three fixed layouts against the fixed-layout oracle;
- beyond: 256 layouts from seed 2026, against the teacher alone (its `vs_teacher`).

Each row gives the mean return and goal rate per set and the ratios, and when the run's
validation curve first reached 0.95 of the oracle (`optimality_validation`, which a run trained
with num_validation_layouts=64 writes at every chunk; older runs have only the evaluation-set
curve, `optimality_random`, and are timed on it, which the `curve` column says); the teacher
alone is the first row. `agreement` is the fraction of a policy's own steps on the validation
layouts where it takes its teacher's action (the aimed teacher with the run's aim_search; the
teacher alone is a row for each search the runs used). A policy is played greedily from the
run's last checkpoint, as `play` plays it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import gdqn_jax
from gdqn_jax.env.params import FIXED_NAMES, fixed_layouts
from gdqn_jax.env.rollout import rollout
from gdqn_jax.env.state import state_from_obs
from gdqn_jax.oracle.results import eval_layouts, shipped_oracle, summary, validation_layouts
from gdqn_jax.policy import controller_policy
from gdqn_jax.teachers import aimed

BEYOND_SEED = 2026  # neither the evaluation's (2024) nor the validation's (2025)
TEACHER_BONUS = 100.0  # the striker's aimed teacher (aim_goal_bonus=100)


def layout_sets(params) -> dict[str, np.ndarray]:
    def arr(layouts):
        return np.asarray(list(layouts.values()), np.float32)

    def first(num, seed):
        return arr(eval_layouts(params, num, 256, seed))

    fixed = fixed_layouts("paper")
    return {"validation": arr(validation_layouts(params, 64)), "evaluation": first(64, 2024),
            "beyond": first(256, BEYOND_SEED),
            "fixed": np.asarray([fixed[n] for n in FIXED_NAMES], np.float32)}


def play_sets(env, params, policy, sets) -> dict[str, dict[str, np.ndarray]]:
    """Every set's returns and goals under `policy(obs) -> grid action`, one program per set."""
    out = {}
    for name, xy in sets.items():
        res = jax.jit(jax.vmap(lambda p: rollout(env, params, p, policy)))(jnp.asarray(xy))
        out[name] = {"ret": np.asarray(res.ret), "goal": np.asarray(res.goal)}
    return out


def agreement(env, params, policy, teacher_policy, xy) -> float:
    """The fraction of the policy's own greedy steps from the layouts `xy` (every step of each
    episode) on which its action is the teacher's in that state: how closely it copies its
    teacher where it goes (DAgger's measure), not where the teacher would have gone."""
    from gdqn_jax.env.state import observation

    def one(p):
        traj = rollout(env, params, p, policy, record=True).trajectory
        obs = jax.vmap(observation)(jax.tree.map(lambda x: x[:-1], traj.states))
        same = traj.action == jax.vmap(teacher_policy)(obs)
        return jnp.sum(same & traj.live), jnp.sum(traj.live)

    same, live = jax.jit(jax.vmap(one))(jnp.asarray(xy))
    return float(np.sum(same) / np.sum(live))


def score(played, teacher, oracles) -> dict[str, float]:
    row = {}
    for name in ("validation", "evaluation", "beyond"):
        row[f"{name}_return"] = float(played[name]["ret"].mean())
        row[f"{name}_goal_rate"] = float(played[name]["goal"].mean())
    for name in ("validation", "evaluation"):
        row[f"{name}_optimality"] = row[f"{name}_return"] / oracles[name]
    row["beyond_vs_teacher"] = row["beyond_return"] / float(teacher["beyond"]["ret"].mean())
    fixed = played["fixed"]["ret"] / oracles["fixed"]
    row.update({f"optimality_{n}": float(v) for n, v in zip(FIXED_NAMES, fixed, strict=True)})
    row["fixed_goals"] = int(played["fixed"]["goal"].sum())
    return row


def time_to(run: Path, seed: int, target: float = 0.95):
    """(env steps, wall seconds, curve) at which the seed's validation curve (metrics.csv's
    optimality_validation, one point per chunk; optimality_random, the evaluation set's, in a
    run without one) first reaches `target`; the seconds are the run's chunk times summed to that
    chunk (all of its seeds train together). (None, None, curve): never."""
    from gdqn_jax import runs

    rows = [r for r in runs.read_csv(run / "metrics.csv") if int(r["seed"]) == seed]
    curve = "validation" if rows and rows[0].get("optimality_validation") else "evaluation"
    column = "optimality_validation" if curve == "validation" else "optimality_random"
    wall = {int(t["env_steps"]): float(t["chunk_seconds"])
            for t in runs.read_csv(run / "timings.csv") if t["chunk_seconds"]}
    for r in rows:
        if float(r[column] or "nan") >= target:
            step = int(r["env_steps"])
            return step, sum(s for k, s in wall.items() if k <= step), curve
    return None, None, curve


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("runs", nargs="*", help="run folders (every seed of each is scored)")
    p.add_argument("--out", required=True)
    p.add_argument("--controllers-only", action="store_true",
                   help="score only the learned-aim runs' controllers (their aim network is "
                        "fitted when the run starts and then frozen, so a one-chunk run of a "
                        "seed holds the full run's)")
    args = p.parse_args(argv)
    val = shipped_oracle("paper", "validation")
    if val is None:
        print("no shipped validation oracle (gdqn_jax/oracle/data/paper_validation.json)",
              file=sys.stderr)
        return 2
    env, params = gdqn_jax.make()
    sets = layout_sets(params)
    fixed_oracle = {e["name"]: e["best_return"] for e in shipped_oracle("paper", "fixed")
                    ["layouts"]}
    oracles = {"validation": summary(val)["best_return"],
               "evaluation": summary(shipped_oracle("paper", "eval"))["best_return"],
               "fixed": np.asarray([fixed_oracle[n] for n in FIXED_NAMES])}

    def teacher_policy(search_margin):
        search, margin = search_margin
        return lambda obs: aimed.aimed_teacher_action(state_from_obs(obs), params,
                                                      TEACHER_BONUS, search=search, margin=margin)

    def teacher_of(config):  # (aim_search, aim_margin) of a run's config
        return (config.get("aim_search", "grid"), float(config.get("aim_margin",
                                                                   aimed.AIM_MARGIN)))

    configs = {run: json.loads((Path(run) / "config.json").read_text()) for run in args.runs}
    default = ("grid", aimed.AIM_MARGIN)
    searches = [default] + sorted({teacher_of(c["config"]) for c in configs.values()} -
                                  {default})
    teachers = {k: play_sets(env, params, teacher_policy(k), sets) for k in searches}
    # every run is measured against the teacher that trained it (its aim_search and margin);
    # the "beyond" ratio is always against the first row's teacher, the default one's

    def teacher_name(k):
        extra = "" if k[0] == "grid" else f", aim_search={k[0]}"
        extra += "" if k[1] == aimed.AIM_MARGIN else f", aim_margin={k[1]:g}"
        return f"teacher alone (aimed, goal bonus 100{extra})"

    teacher = teachers[default]
    rows = [{"run": teacher_name(k), "seed": None, **score(teachers[k], teacher, oracles)}
            for k in searches]
    for run in args.runs:
        seeds = configs[run]["seeds"]
        own = teacher_policy(teacher_of(configs[run]["config"]))
        refined = bool(configs[run]["config"].get("aim_refine"))
        for seed in seeds:
            pol = gdqn_jax.load_policy(run, seed=seed)
            # a learned-aim run's fitted (refined) aim flown by the teacher's controller, as
            # `play --controller` builds it from the run
            ctl = (controller_policy(pol).grid_act
                   if configs[run]["config"].get("features") == "learned_aim" else None)
            if not args.controllers_only:
                played = play_sets(env, params, pol.grid_act, sets)
                steps, wall, curve = time_to(Path(run), seed)
                rows.append({"run": str(run), "seed": seed, **score(played, teacher, oracles),
                             # its teacher: the refined controller, in an aim_refine run
                             "agreement": agreement(env, params, pol.grid_act,
                                                    ctl if refined else own,
                                                    sets["validation"]),
                             "steps_to_0.95": steps, "seconds_to_0.95": wall, "curve": curve})
            if ctl is not None:
                who = "the refined controller" if refined else "its aim network's controller"
                rows.append({"run": f"{run} ({who})", "seed": seed,
                             **score(play_sets(env, params, ctl, sets), teacher, oracles)})
    Path(args.out).parent.mkdir(parents=True, exist_ok=True)
    Path(args.out).write_text(json.dumps(rows, indent=1))
    cols = ["validation_optimality", "evaluation_optimality", "evaluation_goal_rate",
            "beyond_vs_teacher", "optimality_left", "optimality_middle", "optimality_right",
            "fixed_goals", "agreement", "steps_to_0.95", "seconds_to_0.95", "curve"]
    print("| run | seed | " + " | ".join(cols) + " |")
    print("|---|---|" + "---|" * len(cols))
    for r in rows:
        vals = [f"{r.get(c):.3f}" if isinstance(r.get(c), float) else str(r.get(c, "")) for c in
                cols]
        print(f"| {r['run']} | {r['seed']} | " + " | ".join(vals) + " |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
