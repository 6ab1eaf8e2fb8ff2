"""Issue 10's credit-assignment table: the discounted return, from the first step, of the strikes
on the three fixed layouts, for the paper's teacher, the oracle's plan, and optionally the greedy
policy of a trained run (its last checkpoint).

    python experiments/discounted_returns.py [--run DIR ...] [--seed S] [--markdown]

G_gamma = sum_t gamma^t r_t over the episode, at gamma = 1 (the score), 0.99 (this project's
default) and 0.999 (the authors'). A learner that maximises G_gamma prefers the oracle's slower
strike only where its G_gamma is larger.
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

import gdqn_jax
from gdqn_jax.env.strike import state_at
from gdqn_jax.oracle.results import shipped_oracle_plans

GAMMAS = (1.0, 0.99, 0.999)


def rollout_rewards(env, params, puck_xy, policy, max_steps: int) -> tuple[np.ndarray, bool]:
    """Rewards of one episode of `policy(state, t) -> grid action` from a layout, and its goal."""
    state = state_at(params, jnp.asarray(puck_xy, jnp.float32))
    step = jax.jit(lambda s, a: env.step(None, s, a, params))
    rewards, goal = [], False
    for t in range(max_steps):
        _, state, r, term, trunc, info = step(state, policy(state, t))
        rewards.append(float(r))
        goal = bool(info["goal"])
        if bool(term) or bool(trunc):
            break
    return np.asarray(rewards), goal


def discounted(rewards: np.ndarray, gamma: float) -> float:
    return float(np.sum(rewards * gamma ** np.arange(len(rewards))))


def learned_policy(run_dir: str, seed: int):
    from gdqn_jax import runs
    from gdqn_jax.runner import RunSpec, build

    spec = RunSpec.from_json(runs.read_json(f"{run_dir}/config.json"))
    prog = build(spec)
    ts, _ = runs.load_checkpoint(run_dir, prog["init"](prog["keys"], prog["hparams"]))
    b = [s for _, s in spec.batch].index(seed)
    net = jax.tree.map(lambda x: x[b], ts.params)
    act = jax.jit(lambda obs: prog["trainer"].policy(net, obs))
    return lambda state, t: act(gdqn_jax.env.strike.observation(state))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--run", action="append", default=[], help="a run folder (repeatable)")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--markdown", action="store_true")
    args = ap.parse_args()
    env, params = gdqn_jax.make()
    cap = int(params.max_steps_in_episode)
    plans = shipped_oracle_plans("paper")
    teacher = jax.jit(lambda s: env.teacher_action(s, params))
    aimed = jax.jit(lambda s: env.aimed_teacher_action(s, params))
    rows = []
    for name, entry in plans.items():
        actions = entry["actions"]
        policies = {
            "teacher (Section 4.5)": lambda s, t: teacher(s),
            "oracle plan": lambda s, t, a=actions: a[min(t, len(a) - 1)],
            "aimed teacher": lambda s, t: aimed(s),
        }
        for run in args.run:
            policies[f"learned ({run}, seed {args.seed})"] = learned_policy(run, args.seed)
        for who, pol in policies.items():
            r, goal = rollout_rewards(env, params, entry["puck_xy"], pol, cap)
            rows.append([name, who, len(r), goal, *(discounted(r, g) for g in GAMMAS)])
    head = ["layout", "policy", "steps", "goal", *(f"G at {g:g}" for g in GAMMAS)]
    if args.markdown:
        print("| " + " | ".join(head) + " |\n|" + "---|" * len(head))
        for row in rows:
            print("| " + " | ".join(f"{v:.1f}" if isinstance(v, float) else str(v)
                                    for v in row) + " |")
    else:
        for row in rows:
            print(*(f"{v:.1f}" if isinstance(v, float) else str(v) for v in row), sep="\t")


if __name__ == "__main__":
    main()
