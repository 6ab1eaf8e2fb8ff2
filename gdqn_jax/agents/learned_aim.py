"""A learned aim: the aimed teacher's choice of strike, fitted once into a small network.

The aimed teacher's aim (`gdqn_jax.teachers.aimed.aim`) is a function of the puck at rest alone, and
with the per-mode search (`aim_search="modes"`) a piecewise smooth one: one of three strike
modes (straight at the goal, off the +y wall, off the -y wall) and, within each, a smooth angle.
`AimNet` holds that map as 3 mode logits and 3 angles (one per mode) of the puck's position;
its aim is the angle of the likeliest mode. `fit_aim` fits it by supervised learning on pucks
drawn from the spawn box, each labelled by the teacher's search, before training starts: the
search, and the impact model inside it, serve in training only.

With `aim_refine`, `fit_offset` then improves on the teacher: the fitted aim, turned by a grid
of small offsets, is flown by the teacher's controller through the env, and `OffsetNet` learns
the offset of each puck that maximises those flown returns. The searched aim keeps a margin
against its impact model's error; the strikes themselves say which side of it pays.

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
import numpy as np
import optax

from gdqn_jax.agents.networks import QNetwork
from gdqn_jax.env.params import EnvParams
from gdqn_jax.env.state import state_at, state_from_obs
from gdqn_jax.env.strike import transition
from gdqn_jax.teachers import aimed

NUM_MODES = 3  # aimed.strike_mode: direct, off +y, off -y
AIM_HIDDEN = (64, 64, 64)
# The fit, measured against the per-mode search on the paper table's validation and beyond
# layouts (docs/notes/learning-study.md, round 6; experiments/study.py aim-map): a median aim
# error of 0.07-0.09 degrees, 0-2.3% of pucks in the other mode (next to a mode border, where
# both modes score alike), and the teacher's own controller flying the learned aim scores what
# it scores with the searched one.
FIT_PUCKS = 16384
FIT_STEPS = 4000
FIT_BATCH = 512
FIT_LR = 3e-3
ANGLE_WEIGHT = 100.0  # rad^2 against the mode's cross-entropy: 0.1 rad of error costs 1 nat
# The refinement by returns (`fit_offset`, docs/notes/learning-study.md, round 7): on REFINE_PUCKS
# pucks, the fitted aim turned by each of REFINE_OFFSETS is flown by the aimed teacher's
# controller through the env, and a small network learns the offset that maximises those
# flown returns (each offset scored by its worst return within +-REFINE_WINDOW grid steps).
REFINE_STEP = float(np.deg2rad(0.1))
REFINE_OFFSETS = (np.arange(-12, 13) * REFINE_STEP).astype(np.float32)  # +-1.2 degrees
REFINE_WINDOW = 1  # grid steps each side: +-0.1 degrees
REFINE_PUCKS = 4096
REFINE_STEPS = 4000
REFINE_BATCH = 16  # pucks flown in lockstep (a while loop under vmap runs to its slowest)


def _spawn_box(params: EnvParams):
    return (jnp.stack([params.spawn_x_lo, params.spawn_y_lo]),
            jnp.stack([params.spawn_x_hi, params.spawn_y_hi]))


def spawn_pucks(key: jax.Array, n: int, params: EnvParams) -> jax.Array:
    """n puck positions [n, 2] drawn uniformly from the spawn box: the fits' training pucks,
    never the layout sets."""
    lo, hi = _spawn_box(params)
    return jax.random.uniform(key, (n, 2), minval=lo, maxval=hi)


def scaled_pucks(pucks: jax.Array, params: EnvParams) -> jax.Array:
    lo, hi = _spawn_box(params)
    return (pucks - (lo + hi) / 2) / ((hi - lo) / 2)


def puck_input(obs: jax.Array, params: EnvParams) -> jax.Array:
    """The puck's position [..., 2] of observations [..., 8], scaled to [-1, 1] over the spawn
    box."""
    return scaled_pucks(jnp.stack([obs[..., 4], obs[..., 6]], axis=-1), params)


# The table's mirror y -> -y swaps the two bank modes and turns every angle over: the outputs'
# order and signs under it (logits of direct, +y, -y; then their angles).
MIRROR_ORDER = np.asarray([0, 2, 1, 3, 5, 4])
MIRROR_SIGN = np.asarray([1, 1, 1, -1, -1, -1], np.float32)


class AimNet(nn.Module):
    """Scaled puck position [..., 2] -> (mode logits [..., 3], angles [..., 3] in rad).

    `symmetric` makes it equivariant under the table's mirror (the spawn box, the home, the
    goal and the physics are symmetric in y, and so is the teacher's aim): the mean of the
    network's outputs at the puck and, mirrored back, at its mirror image. At y = 0 the two bank
    modes then tie exactly and their angles are opposite; each bank angle learns from the
    pucks of both halves, the mode border included (docs/notes/learning-study.md, round 9)."""

    hidden: Sequence[int] = AIM_HIDDEN
    symmetric: bool = False
    # The input's mirror: (column order, signs) of the mirrored input. The scaled puck's y
    # turns over; the goal-conditioned aim's is agents.skills.AIM_INPUT_MIRROR.
    input_mirror: tuple = ((0, 1), (1.0, -1.0))

    @nn.compact
    def __call__(self, x: jax.Array):
        layers = [nn.Dense(size) for size in self.hidden] + [nn.Dense(2 * NUM_MODES)]

        def mlp(x):
            for layer in layers[:-1]:
                x = nn.relu(layer(x))
            return layers[-1](x)

        out = mlp(x)
        if self.symmetric:
            order, sign = self.input_mirror
            mirrored = mlp(x[..., np.asarray(order)] * jnp.asarray(sign, x.dtype))
            out = 0.5 * (out + mirrored[..., MIRROR_ORDER] * MIRROR_SIGN)
        return out[..., :NUM_MODES], out[..., NUM_MODES:]


def aim_hidden(aim_params) -> tuple[int, ...]:
    """The hidden widths of an AimNet (or OffsetNet) from its parameters: its Dense layers'
    output sizes, the last (the output) left out."""
    dense = sorted(aim_params, key=lambda name: int(name.split("_")[-1]))
    return tuple(int(aim_params[name]["kernel"].shape[1]) for name in dense[:-1])


def _angle_of(angles: jax.Array, mode: jax.Array) -> jax.Array:
    return jnp.take_along_axis(angles, mode[..., None], axis=-1)[..., 0]


def aim_of(logits: jax.Array, angles: jax.Array) -> jax.Array:
    """The angle of the likeliest mode."""
    return _angle_of(angles, jnp.argmax(logits, axis=-1))


def fitted_aim(aim_params, puck_pos: jax.Array, params: EnvParams,
               offset_params=None, symmetric: bool = False) -> jax.Array:
    """The fitted aim network's aim for a puck at rest at puck_pos [..., 2] (`aim_of`), plus
    the refinement's offset where `offset_params` (OffsetNet's) are given. `symmetric`: the
    network's (AimNet.symmetric, TrainConfig.aim_symmetric)."""
    x = scaled_pucks(puck_pos, params)
    net = AimNet(aim_hidden(aim_params), symmetric)
    theta = aim_of(*net.apply({"params": aim_params}, x))
    if offset_params is not None:
        theta = theta + OffsetNet().apply({"params": offset_params}, x)
    return theta


def refined_controller(net_params, params: EnvParams, symmetric: bool = False
                       ) -> Callable[[jax.Array], jax.Array]:
    """obs [8] -> grid action: the aimed teacher's controller flying the run's refined aim
    (`fitted_aim` of an `aim_refine` run's network parameters, `Policy.params`), with no search
    and no impact model: the aim that the Q-network of that run sees, flown closed loop."""
    return aim_controller(net_params, params, refined=True, symmetric=symmetric)


def aim_controller(net_params, params: EnvParams, refined: bool = False,
                   symmetric: bool = False) -> Callable[[jax.Array], jax.Array]:
    """obs [8] -> grid action: the aimed teacher's controller flying a features="learned_aim"
    run's fitted aim (`Policy.params`; with `refined`, plus its offset network's), with no
    search and no impact model. `symmetric`: the run's aim_symmetric."""
    w = net_params["params"]

    def act(obs):
        state = state_from_obs(obs)
        theta = fitted_aim(w["aim"], state.puck_pos, params, w["aim_offset"] if refined else None,
                           symmetric)
        return aimed.aimed_teacher_action(state, params, 0.0, theta)

    return act


class AimedQNetwork(nn.Module):
    """Q(s, .) on raw obs [..., 8]: `features(obs, aim)` of the aim network's (frozen) aim,
    plus the offset network's with `refine`."""

    features: Callable  # (obs, aim) -> the Q-network's input (make_features("learned_aim"))
    env_params: EnvParams
    hidden: Sequence[int] = (256, 256)
    num_actions: int = 25
    layer_norm: bool = False
    refine: bool = False  # the aim plus a refinement offset (OffsetNet "aim_offset")
    aim_hidden: Sequence[int] = AIM_HIDDEN  # the aim network's (AimNet)
    aim_symmetric: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        obs = jnp.asarray(obs, jnp.float32)
        x = puck_input(obs, self.env_params)
        theta = aim_of(*AimNet(self.aim_hidden, self.aim_symmetric, name="aim")(x))
        if self.refine:
            theta = theta + OffsetNet(name="aim_offset")(x)
        theta = jax.lax.stop_gradient(theta)
        x = self.features(obs, theta)
        return QNetwork(self.hidden, self.num_actions, self.layer_norm, name="q")(x)


def aim_labels(pucks: jax.Array, params: EnvParams, goal_bonus: float, search: str,
               margin=None):
    """The teacher's aim (its search's margin: `margin`, None for aimed.AIM_MARGIN) and its
    strike mode for each puck [N, 2]."""
    theta = jax.vmap(lambda p: aimed.aim(p, params, goal_bonus, search, margin))(pucks)
    mode = jax.vmap(lambda p, t: aimed.strike_mode(p, t, params))(pucks, theta)
    return theta, mode


def flown_return(puck: jax.Array, theta: jax.Array, params: EnvParams,
                 goal_bonus: float = 0.0) -> jax.Array:
    """The return of one episode from the layout `puck`, the mallet at home, flown by the aimed
    teacher's controller towards the contact normal `theta` (fixed over the episode): the
    env's rewards summed until the episode ends, plus `goal_bonus` if it ends in a goal (the
    teacher's search prefers goals by as much)."""
    ret, goal = flown_episode(puck, theta, params)
    return ret + jnp.where(goal, goal_bonus, 0.0)


def flown_episode(puck: jax.Array, theta: jax.Array, params: EnvParams):
    """(return, goal) of the episode `flown_return` flies: the env's rewards summed until the
    episode ends (a while loop: it stops at the end), and whether it ends in a goal."""

    def cond(carry):
        return ~carry[1]

    def body(carry):
        state, _, ret, _ = carry
        ix, iy, _ = aimed.aimed_accel_levels(state, params, 0.0, theta)
        accel = aimed.grid_levels(params)[jnp.stack([ix, iy])]
        state, reward, terminated, truncated, info = transition(state, accel, params)
        return state, terminated | truncated, ret + reward, info["goal"]

    init = (state_at(params, puck), jnp.bool_(False), jnp.float32(0), jnp.bool_(False))
    _, _, ret, goal = jax.lax.while_loop(cond, body, init)
    return ret, goal


def flown_returns(pucks: jax.Array, theta: jax.Array, offsets: jax.Array,
                  params: EnvParams, goal_bonus: float = 0.0) -> jax.Array:
    """[N, K]: `flown_return` of each puck [N, 2] towards its aim theta [N] turned by each of
    `offsets` [K]."""

    def one(args):
        puck, th = args
        return jax.vmap(lambda o: flown_return(puck, th + o, params, goal_bonus))(offsets)

    return jax.lax.map(one, (pucks, theta), batch_size=REFINE_BATCH)


def window_min(returns: jax.Array, window: int) -> jax.Array:
    """Each offset's worst return [..., K] within +-`window` grid steps of it; steps beyond
    either end of the grid are left out (an end is scored by what lies inside)."""
    if window == 0:
        return returns
    k = returns.shape[-1]
    pad = [(0, 0)] * (returns.ndim - 1) + [(window, window)]
    padded = jnp.pad(returns, pad, constant_values=jnp.inf)
    return jnp.min(jnp.stack([padded[..., i:i + k] for i in range(2 * window + 1)]), axis=0)


def interpolated_return(returns: jax.Array, offset: jax.Array, offsets: jax.Array) -> jax.Array:
    """The piecewise-linear interpolation [N] of returns [N, K], given on the evenly spaced
    grid `offsets` [K], at offset [N] (clipped to the grid): a differentiable score of an
    offset between the flown ones."""
    k = offsets.shape[0]
    step = offsets[1] - offsets[0]
    u = jnp.clip((offset - offsets[0]) / step, 0.0, k - 1.0)
    i = jnp.minimum(jnp.floor(u).astype(jnp.int32), k - 2)
    f = u - i
    r0 = jnp.take_along_axis(returns, i[:, None], axis=1)[:, 0]
    r1 = jnp.take_along_axis(returns, i[:, None] + 1, axis=1)[:, 0]
    return r0 + f * (r1 - r0)


class OffsetNet(nn.Module):
    """Scaled puck position [..., 2] -> an offset of the fitted aim [...] in rad, within the
    refinement's grid (tanh-bounded)."""

    hidden: Sequence[int] = AIM_HIDDEN

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for size in self.hidden:
            x = nn.relu(nn.Dense(size)(x))
        return jnp.tanh(nn.Dense(1)(x)[..., 0]) * float(np.max(REFINE_OFFSETS))


def adam_fit(key: jax.Array, weights, loss: Callable, steps: int, num: int):
    """`weights` after `steps` Adam steps on `loss(weights, rows)`, each on FIT_BATCH rows drawn
    uniformly with replacement from [0, num) by the steps' keys (`key` split), the rate
    cosine-decayed from FIT_LR: the loop of every fit here (the aim, its offset, the skills')."""
    opt = optax.adam(optax.cosine_decay_schedule(FIT_LR, steps))

    def step(carry, k):
        w, state = carry
        grads = jax.grad(loss)(w, jax.random.randint(k, (FIT_BATCH,), 0, num))
        updates, state = opt.update(grads, state, w)
        return (optax.apply_updates(w, updates), state), None

    (weights, _), _ = jax.lax.scan(step, (weights, opt.init(weights)),
                                   jax.random.split(key, steps))
    return weights


def fit_offset(key: jax.Array, offset_params, aim_params, params: EnvParams,
               goal_bonus: float = 0.0, symmetric: bool = False):
    """`offset_params` (OffsetNet's) fitted to maximise the flown returns of the fitted aim
    network's aim plus the offset: on REFINE_PUCKS pucks drawn from the spawn box, each
    puck's aim turned by each of REFINE_OFFSETS is flown by the aimed teacher's controller
    (`flown_returns`: the env, in training only, is the judge; a goal earns `goal_bonus` more,
    as in the teacher's search), each offset scored by its worst return within
    +-REFINE_WINDOW grid steps (`window_min`); then Adam ascends the mean interpolated score
    (`interpolated_return`) for REFINE_STEPS minibatch steps. The search scores a strike by
    the impact model at the speed its run-up allows and keeps a margin (aimed.AIM_MARGIN)
    against the model's error; the flown returns say which side of the margin pays, which a
    smooth function of the puck can learn only in part (round 7). `symmetric`: the aim
    network's (AimNet.symmetric)."""
    puck_key, batch_key = jax.random.split(key)
    pucks = spawn_pucks(puck_key, REFINE_PUCKS, params)
    x = scaled_pucks(pucks, params)
    base = jax.lax.stop_gradient(fitted_aim(aim_params, pucks, params, symmetric=symmetric))
    offsets = jnp.asarray(REFINE_OFFSETS)
    score = window_min(flown_returns(pucks, base, offsets, params, goal_bonus), REFINE_WINDOW)
    net = OffsetNet()

    def loss(w, i):
        return -jnp.mean(interpolated_return(score[i], net.apply({"params": w}, x[i]), offsets))

    return adam_fit(batch_key, offset_params, loss, REFINE_STEPS, REFINE_PUCKS)


def fit_aim(key: jax.Array, aim_params, params: EnvParams, goal_bonus: float = 0.0,
            search: str = "modes", margin=None, num_pucks: int = FIT_PUCKS,
            steps: int = FIT_STEPS, symmetric: bool = False):
    """`aim_params` (AimNet's) fitted to the teacher's aim on FIT_PUCKS pucks drawn uniformly
    from the spawn box: Adam on FIT_BATCH-puck minibatches for FIT_STEPS steps, the rate
    cosine-decayed from FIT_LR; the loss is the mode's cross-entropy plus ANGLE_WEIGHT times
    the squared error of the labelled mode's angle. `margin`: the teacher's search's
    (`aimed.aim`; None for aimed.AIM_MARGIN); `num_pucks` and `steps` in place of FIT_PUCKS
    and FIT_STEPS; the network's widths are those of `aim_params` (`aim_hidden`), and
    `symmetric` its AimNet.symmetric."""
    puck_key, batch_key = jax.random.split(key)
    pucks = spawn_pucks(puck_key, num_pucks, params)
    theta, mode = aim_labels(pucks, params, goal_bonus, search, margin)
    x = scaled_pucks(pucks, params)
    net = AimNet(aim_hidden(aim_params), symmetric)

    def loss(w, i):
        logits, angles = net.apply({"params": w}, x[i])
        ce = optax.softmax_cross_entropy_with_integer_labels(logits, mode[i])
        err = _angle_of(angles, mode[i]) - theta[i]
        return jnp.mean(ce + ANGLE_WEIGHT * err**2)

    return adam_fit(batch_key, aim_params, loss, steps, num_pucks)
