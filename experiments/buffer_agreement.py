"""How closely a trained striker copies its teacher on the data it learned from: for each seed of
each run folder, the fraction of the states in its final replay buffer (the learner's own and the
guided ones alike, each stored with the teacher's action as its label, `imitation=every`) where
the final network's greedy action is that label. Against `agreement` in standalone_study.py (on
the policy's own greedy episodes), it tells a network that cannot fit its labels from one whose
fit does not carry to the states it reaches.

    python experiments/buffer_agreement.py RUN_DIR [RUN_DIR ...]
"""

from __future__ import annotations

import sys

import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax import runs
from gdqn_jax.agents.features import obs_scale
from gdqn_jax.runner import RunSpec, build


def buffer_agreement(run: str) -> list[tuple[int, float, int]]:
    """[(seed, agreement, states)] of a run folder trained with imitation=every."""
    spec = RunSpec.from_json(runs.read_json(f"{run}/config.json"))
    if spec.config.guidance.imitation != "every":
        raise SystemExit(f"{run}: trained with imitation={spec.config.guidance.imitation!r}; "
                         "its buffer "
                         "holds no label for every state")
    prog = build(spec)
    ts, _ = runs.load_checkpoint(run, prog["init"](prog["keys"], prog["hparams"]))
    scale = obs_scale(prog["env_params"])
    greedy = jax.jit(lambda p, o: jnp.argmax(prog["trainer"].q_values(p, o), axis=-1))
    out = []
    for b, (_, seed) in enumerate(spec.batch):
        one = jax.tree.map(lambda x, b=b: x[b], ts)
        n = int(one.buffer.size)
        data = one.buffer.data
        obs = data.obs[:n, :8] * scale  # the stored features begin with obs / obs_scale
        same = np.asarray(greedy(one.params, obs)) == np.asarray(data.teacher[:n])
        out.append((seed, float(same.mean()), n))
    return out


def main(argv=None) -> int:
    for run in (argv if argv is not None else sys.argv[1:]):
        for seed, agree, n in buffer_agreement(run):
            print(f"| {run} | {seed} | {agree:.3f} | {n:,} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
