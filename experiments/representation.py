"""Is the Q-network's input the wall across layouts? DAgger on the aimed teacher, per input.

Hypothesis: on random layouts the learner stalls at ~0.7 of the oracle because the raw
observation [m, v_m, p, v_p] makes the aimed strike hard to represent, not because of the RL.
Refuted if a network fed the raw observation, trained by DAgger (Ross et al. 2011) to copy the
aimed teacher on the states its own greedy policy visits, reaches >= 0.9 of the oracle on the
evaluation layouts: then the function class can hold the skill and the RL is what fails.

Each round rolls out the current greedy policy (round 0: the teacher) from `--tables` random
layouts of the training key, labels every state with the teacher's action, appends them to the
data, and takes `--updates` Adam steps of cross-entropy on minibatches of the data. The score is
the greedy policy's mean return on the first 64 evaluation layouts (the shipped random-layout
oracle's set) over the oracle's 637.8, as `optimality_random` in metrics.csv; `below_half` counts
the layouts where it scores under half the oracle's return there (stalls at -75, wall hits,
whiffs), `median_ratio` is the median of the per-layout ratio.

    python experiments/representation.py --features raw|geom|aim [--rounds 8] [--hidden 256,256]
"""

from __future__ import annotations

import argparse
import json
import time

import jax
import jax.numpy as jnp
import numpy as np
import optax

from gdqn_jax.agents.features import FEATURES, make_features
from gdqn_jax.agents.networks import MLP
from gdqn_jax.env import NUM_ACTIONS, StrikeEnv, make_params
from gdqn_jax.env.rollout import OnState, rollout
from gdqn_jax.env.state import observation, sample_layout
from gdqn_jax.evaluate import make_eval_set
from gdqn_jax.oracle import shipped_best_returns
from gdqn_jax.teachers import aimed_teacher_action


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("--features", choices=FEATURES, default="raw")
    ap.add_argument("--rounds", type=int, default=8)
    ap.add_argument("--tables", type=int, default=512)
    ap.add_argument("--updates", type=int, default=4000)
    ap.add_argument("--batch", type=int, default=512)
    ap.add_argument("--hidden", default="256,256")
    ap.add_argument("--lr", type=float, default=1e-3)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)

    env, params = StrikeEnv(), make_params("paper")
    feats = make_features(args.features, params)
    net = MLP(tuple(int(h) for h in args.hidden.split(",")), NUM_ACTIONS)
    key = jax.random.key(args.seed)
    pkey, key = jax.random.split(key)
    net_params = net.init(pkey, feats(jnp.zeros(8)))
    opt = optax.adam(args.lr)
    opt_state = opt.init(net_params)
    max_steps = int(params.max_steps_in_episode)
    teacher = OnState(lambda s: aimed_teacher_action(s, params))
    q = lambda p, obs: net.apply(p, feats(obs))

    @jax.jit
    def collect(net_params, key, use_teacher):
        layouts = jax.vmap(sample_layout, in_axes=(0, None))(
            jax.random.split(key, args.tables), params)

        act = lambda obs: jnp.where(use_teacher, teacher(obs), jnp.argmax(q(net_params, obs)))

        def episode(xy):
            traj = rollout(env, params, xy, act, max_steps, record=True).trajectory
            obs = jax.vmap(observation)(jax.tree.map(lambda x: x[:-1], traj.states))
            return obs, jax.vmap(teacher)(obs), traj.live

        return jax.vmap(episode)(layouts)

    @jax.jit
    def train(net_params, opt_state, obs, labels, key):
        def loss(p, o, y):
            logits = net.apply(p, o)  # o: features, computed once per round
            return optax.softmax_cross_entropy_with_integer_labels(logits, y).mean()

        def body(carry, k):
            p, s = carry
            idx = jax.random.randint(k, (args.batch,), 0, obs.shape[0])
            value, g = jax.value_and_grad(loss)(p, obs[idx], labels[idx])
            up, s = opt.update(g, s, p)
            return (optax.apply_updates(p, up), s), value

        (p, s), ls = jax.lax.scan(body, (net_params, opt_state),
                                  jax.random.split(key, args.updates))
        acc = jnp.mean(jnp.argmax(net.apply(p, obs[:20000]), -1) == labels[:20000])
        return p, s, ls[-100:].mean(), acc

    eval_set = make_eval_set(env, params, "paper", 256, 2024)
    best = list(shipped_best_returns("paper", "eval").values())
    k, oracle_mean = len(best), float(np.mean(best))

    @jax.jit
    def evaluate(net_params):
        act = lambda obs: jnp.argmax(q(net_params, obs))
        roll = jax.vmap(lambda xy: rollout(env, params, xy, act, max_steps))
        rnd, fix = roll(eval_set.random_layouts[:k]), roll(eval_set.fixed_layouts)
        return rnd.ret, rnd.goal.mean(), fix.ret

    data_o, data_y = [], []
    rows = []
    t0 = time.time()
    for r in range(args.rounds):
        key, ck, tk = jax.random.split(key, 3)
        obs, labels, live = collect(net_params, ck, jnp.bool_(r == 0))
        live = np.asarray(live).reshape(-1)
        data_o.append(np.asarray(obs).reshape(-1, 8)[live])
        data_y.append(np.asarray(labels).reshape(-1)[live])
        all_o, all_y = jnp.asarray(np.concatenate(data_o)), jnp.asarray(np.concatenate(data_y))
        all_f = jax.jit(feats)(all_o)
        net_params, opt_state, loss, acc = train(net_params, opt_state, all_f, all_y, tk)
        rets, goal, fix = evaluate(net_params)
        rets = np.asarray(rets)
        ret, ratio = rets.mean(), rets / np.asarray(best)
        row = dict(round=r, data=int(all_o.shape[0]), loss=float(loss), train_acc=float(acc),
                   random_return=float(ret), optimality_random=float(ret) / oracle_mean,
                   goal_rate=float(goal), below_half=int(np.sum(ratio < 0.5)),
                   median_ratio=float(np.median(ratio)), fixed=[round(float(x), 1) for x in fix],
                   seconds=round(time.time() - t0, 1))
        rows.append(row)
        print(json.dumps(row), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(dict(args=vars(args), rows=rows), f, indent=1)


if __name__ == "__main__":
    main()
