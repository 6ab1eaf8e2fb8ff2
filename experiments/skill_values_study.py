"""Which fit of the chooser's value head (gdqn_jax.skill_values) ranks the goals best, on the
validation layouts (docs/skills.md, "The fitted chooser").

    python experiments/skill_values_study.py runs/skills-seeds/seed-0 [--pucks 2048 8192]

The greedy episode towards each of the 15 candidate goals is flown from each of the 64
validation layouts (what the rollout chooser computes at decision time); each fit's choice is
scored by the flown return of the goal it picks, beside the best goal's (the rollout chooser)
and the direct goal at the centre's. The fits: mean squared error on N spawn-box pucks (2,048
and 8,192; the default is skill_values.VALUE_PUCKS), and a softmax over the goals ascending the
expected flown return (the choice itself, not the values).
"""

from __future__ import annotations

import argparse

import jax
import jax.numpy as jnp
import numpy as np

import gdqn_jax
from gdqn_jax import skill_values as sv
from gdqn_jax.agents.learned_aim import _scaled, adam_fit, spawn_pucks
from gdqn_jax.oracle.results import entries, shipped_oracle
from gdqn_jax.policy import candidate_goals


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run")
    ap.add_argument("--pucks", type=int, nargs="+", default=[2048, 8192])
    args = ap.parse_args(argv)
    pol = gdqn_jax.load_policy(args.run)
    params = pol.env_params.env
    goals = candidate_goals(params)
    fly = jax.jit(lambda p: sv.flown_skill_returns(pol, p, goals))
    val = jnp.asarray([e["puck_xy"] for e in entries(shipped_oracle("paper", "validation"))
                       .values()], jnp.float32)
    flown_val = np.asarray(fly(val))  # [64, G]
    rows = np.arange(len(val))
    direct = int(np.flatnonzero((np.asarray(goals) == [0.0, 0.0]).all(1))[0])
    print(f"{args.run} (seed {pol.seed}), validation layouts: rollout chooser "
          f"{flown_val.max(1).mean():.1f}, direct at the centre {flown_val[:, direct].mean():.1f}")
    pucks = spawn_pucks(jax.random.key(0), max(args.pucks), params)
    flown = fly(pucks) / sv.VALUE_SCALE  # the first N of these for each N
    x, xv = _scaled(pucks, params), _scaled(val, params)
    net = sv.SkillValueNet(int(goals.shape[0]))
    for n in args.pucks:
        objectives = {
            "mse": lambda w, i: jnp.mean((net.apply({"params": w}, x[i]) - flown[i]) ** 2),
            "softmax": lambda w, i: -jnp.mean(jnp.sum(
                jax.nn.softmax(net.apply({"params": w}, x[i])) * flown[i], -1)),
        }
        for name, loss in objectives.items():
            w = net.init(jax.random.key(1), x[:1])["params"]
            w = jax.jit(lambda k, w, loss=loss, n=n: adam_fit(k, w, loss, sv.VALUE_STEPS, n))(
                jax.random.key(2), w)
            pick = np.asarray(jnp.argmax(net.apply({"params": w}, xv), -1))
            print(f"  {name}, {n} pucks: {flown_val[rows, pick].mean():.1f} "
                  f"(the rollout chooser's goal on {np.mean(pick == flown_val.argmax(1)):.2f})")


if __name__ == "__main__":
    main()
