"""A learned aim: the aimed teacher's choice of strike, fitted once into a small network.

The aimed teacher's aim (`gdqn_jax.env.aimed.aim`) is a function of the puck at rest alone, and
with the per-mode search (`aim_search="modes"`) a piecewise smooth one: one of three strike
modes (straight at the goal, off the +y wall, off the -y wall) and, within each, a smooth angle.
`AimNet` holds that map as 3 mode logits and 3 angles (one per mode) of the puck's position;
its aim is the angle of the likeliest mode. `fit_aim` fits it by supervised learning on pucks
drawn from the spawn box, each labelled by the teacher's search, before training starts: the
search, and the impact model inside it, serve in training only.

`AimedQNetwork` is the Q-network of `features="learned_aim"`: the aim network's aim, with its
gradient stopped (the fit is frozen), gives the closed-form plan features of that strike
(`features.make_features("learned_aim")`: the contact point and the run-up start relative to
the mallet), and the Q-network sees them beside the geometry. At run time the striker's input
is the observation alone: no search, no impact model, no teacher.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import optax

from gdqn_jax.agents.networks import QNetwork
from gdqn_jax.env import aimed
from gdqn_jax.env.params import EnvParams

NUM_MODES = 3  # aimed.strike_mode: direct, off +y, off -y
AIM_HIDDEN = (64, 64, 64)
# The fit, measured against the per-mode search on the paper table's validation and beyond
# layouts (docs/learning-study.md, round 6; experiments/aim_map.py): a median aim error of
# 0.07-0.09 degrees, 0-2.3% of pucks in the other mode (next to a mode border, where both modes
# score alike), and the teacher's own controller flying the learned aim scores what it scores
# with the searched one.
FIT_PUCKS = 16384
FIT_STEPS = 4000
FIT_BATCH = 512
FIT_LR = 3e-3
ANGLE_WEIGHT = 100.0  # rad^2 against the mode's cross-entropy: 0.1 rad of error costs 1 nat


def _spawn_box(params: EnvParams):
    return (jnp.stack([params.spawn_x_lo, params.spawn_y_lo]),
            jnp.stack([params.spawn_x_hi, params.spawn_y_hi]))


def _scaled(pucks: jax.Array, params: EnvParams) -> jax.Array:
    lo, hi = _spawn_box(params)
    return (pucks - (lo + hi) / 2) / ((hi - lo) / 2)


def puck_input(obs: jax.Array, params: EnvParams) -> jax.Array:
    """The puck's position [..., 2] of observations [..., 8], scaled to [-1, 1] over the spawn
    box."""
    return _scaled(jnp.stack([obs[..., 4], obs[..., 6]], axis=-1), params)


class AimNet(nn.Module):
    """Scaled puck position [..., 2] -> (mode logits [..., 3], angles [..., 3] in rad)."""

    hidden: Sequence[int] = AIM_HIDDEN

    @nn.compact
    def __call__(self, x: jax.Array):
        for size in self.hidden:
            x = nn.relu(nn.Dense(size)(x))
        out = nn.Dense(2 * NUM_MODES)(x)
        return out[..., :NUM_MODES], out[..., NUM_MODES:]


def _angle_of(angles: jax.Array, mode: jax.Array) -> jax.Array:
    return jnp.take_along_axis(angles, mode[..., None], axis=-1)[..., 0]


def aim_of(logits: jax.Array, angles: jax.Array) -> jax.Array:
    """The angle of the likeliest mode."""
    return _angle_of(angles, jnp.argmax(logits, axis=-1))


class AimedQNetwork(nn.Module):
    """Q(s, .) on raw obs [..., 8]: `features(obs, aim)` of the aim network's (frozen) aim."""

    features: Callable  # (obs, aim) -> the Q-network's input (make_features("learned_aim"))
    env_params: EnvParams
    hidden: Sequence[int] = (256, 256)
    num_actions: int = 25
    layer_norm: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        obs = jnp.asarray(obs, jnp.float32)
        logits, angles = AimNet(name="aim")(puck_input(obs, self.env_params))
        theta = jax.lax.stop_gradient(aim_of(logits, angles))
        x = self.features(obs, theta)
        return QNetwork(self.hidden, self.num_actions, self.layer_norm, name="q")(x)


def aim_labels(pucks: jax.Array, params: EnvParams, goal_bonus: float, search: str):
    """The teacher's aim and its strike mode for each puck [N, 2]."""
    theta = jax.vmap(lambda p: aimed.aim(p, params, goal_bonus, search))(pucks)
    mode = jax.vmap(lambda p, t: aimed.strike_mode(p, t, params))(pucks, theta)
    return theta, mode


def fit_aim(key: jax.Array, aim_params, params: EnvParams, goal_bonus: float = 0.0,
            search: str = "modes"):
    """`aim_params` (AimNet's) fitted to the teacher's aim on FIT_PUCKS pucks drawn uniformly
    from the spawn box: Adam on FIT_BATCH-puck minibatches for FIT_STEPS steps, the rate
    cosine-decayed from FIT_LR; the loss is the mode's cross-entropy plus ANGLE_WEIGHT times
    the squared error of the labelled mode's angle."""
    puck_key, batch_key = jax.random.split(key)
    lo, hi = _spawn_box(params)
    pucks = jax.random.uniform(puck_key, (FIT_PUCKS, 2), minval=lo, maxval=hi)
    theta, mode = aim_labels(pucks, params, goal_bonus, search)
    x = _scaled(pucks, params)
    net = AimNet()
    opt = optax.adam(optax.cosine_decay_schedule(FIT_LR, FIT_STEPS))

    def loss(w, i):
        logits, angles = net.apply({"params": w}, x[i])
        ce = optax.softmax_cross_entropy_with_integer_labels(logits, mode[i])
        err = _angle_of(angles, mode[i]) - theta[i]
        return jnp.mean(ce + ANGLE_WEIGHT * err**2)

    def step(carry, k):
        w, state = carry
        grads = jax.grad(loss)(w, jax.random.randint(k, (FIT_BATCH,), 0, FIT_PUCKS))
        updates, state = opt.update(grads, state, w)
        return (optax.apply_updates(w, updates), state), None

    (aim_params, _), _ = jax.lax.scan(step, (aim_params, opt.init(aim_params)),
                                      jax.random.split(batch_key, FIT_STEPS))
    return aim_params
