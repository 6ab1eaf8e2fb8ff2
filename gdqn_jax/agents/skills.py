"""The goal-conditioned striker's pieces: one Q-network for every goal, the goal among its inputs.

With `TrainConfig.goals` set, the trainer runs on the goal-conditioned env (`env.goals`): its
observation is the paper's 8 numbers and the episode's goal [y_g, bank]. Everything here is the
stand-alone striker's (gdqn_jax.agents.features, learned_aim) made a function of the goal:

- the features of an observation are the striking env's features under `with_goal(params, g)`
  (the geometry towards the goal's target point, for a bank its mirror image), and the goal
  itself (`goal_input`: y_g over the scoring band, the skill one-hot);
- the learned aim maps the puck and the goal to the skill teacher's aim (`aimed.skill_aim`),
  fitted before training on pucks and goals drawn uniformly, then frozen;
- the guide is the skill teacher of each table's goal, its aim searched once per episode.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np

from gdqn_jax.agents import learned_aim
from gdqn_jax.agents.features import make_features
from gdqn_jax.agents.networks import QNetwork
from gdqn_jax.env import goals
from gdqn_jax.env.goals import GoalParams, with_goal
from gdqn_jax.env.params import GRID_LEVELS, OBS_SIZE, EnvParams
from gdqn_jax.teachers import aimed, skill

GOAL_FEATURES = ("raw", "geom", "line", "learned_aim")  # the sets a goal run may use
GOAL_INPUT_SIZE = 4
# The table's mirror y -> -y on the aim network's input (`aim_input`: the scaled puck x, y, then
# y_g over the band and the skill one-hot direct, +y, -y): y and y_g turn over and the two banks
# trade places. With AimNet's output mirror (the bank modes swapped, the angles negated) the
# goal-conditioned aim is then equivariant: aim(mirrored puck, mirrored goal) = -aim(puck, goal),
# as the skill teacher's searched aim is.
AIM_INPUT_MIRROR = ((0, 1, 2, 3, 5, 4), (1.0, -1.0, -1.0, 1.0, 1.0, 1.0))


# The table's mirror y -> -y on a goal run's observation [m_x, m_vx, m_y, m_vy, p_x, p_vx, p_y,
# p_vy, y_g, bank] (the env, its spawn box, its home and its reward are symmetric in y, and so is
# the skill teacher's aim, to 0.05 degrees), and on the grid's actions: action k is
# (level[k // 5], level[k % 5]) (env.actions.action_grid), so the mirror reverses k % 5.
OBS_MIRROR = np.asarray([1, 1, -1, -1, 1, 1, -1, -1, -1, -1], np.float32)
ACTION_MIRROR = np.asarray([GRID_LEVELS * (k // GRID_LEVELS) + GRID_LEVELS - 1 - k % GRID_LEVELS
                            for k in range(GRID_LEVELS * GRID_LEVELS)], np.int32)


def mirror_rows(batch, chosen):
    """The minibatch (replay.Transition of a goal run, rows [B]) with the rows where `chosen`
    [B] turned over: the observation and the next one mirrored, the action and the teacher's
    label mirrored on the grid; the reward, the discount and the flags stay (the mirror of a
    transition earns what it earns). TrainConfig.mirror_prob's augmentation."""
    pick = chosen[:, None]
    obs = jnp.where(pick, batch.obs * OBS_MIRROR, batch.obs)
    next_obs = jnp.where(pick, batch.next_obs * OBS_MIRROR, batch.next_obs)
    perm = jnp.asarray(ACTION_MIRROR)
    action = jnp.where(chosen, perm[batch.action], batch.action)
    teacher = (None if batch.teacher is None
               else jnp.where(chosen, perm[batch.teacher], batch.teacher))
    return batch.replace(obs=obs, next_obs=next_obs, action=action, teacher=teacher)


def skill_of(bank) -> jax.Array:
    """The skill index (goals.SKILLS) of a bank code 0 / +1 / -1: the strike mode it asks for
    (`aimed.bank_mode`; the skills are listed in the strike modes' order)."""
    return aimed.bank_mode(bank)


def goal_input(goal, params: EnvParams) -> jax.Array:
    """The network's view of goals [..., 2]: y_g over the scoring band, the skill one-hot."""
    goal = jnp.asarray(goal, jnp.float32)
    band = params.goal_half_width - params.puck_radius
    return jnp.concatenate([goal[..., :1] / band,
                            jax.nn.one_hot(skill_of(goal[..., 1]), 3, dtype=jnp.float32)], -1)


def goal_features(kind: str, params: EnvParams) -> Callable:
    """`features(obs[..., 10], aim=None) -> [..., n]`: the striking env's `kind` features of the
    first 8 entries under the goal's params, then `goal_input` of the goal."""
    if kind not in GOAL_FEATURES:
        raise ValueError(f"a goal-conditioned run takes features {list(GOAL_FEATURES)}, got "
                         f"{kind!r}: the aim and advice sets search the teacher's aim at run time")

    def one(obs, theta):
        g = obs[OBS_SIZE:]
        f = make_features(kind, with_goal(params, g))(obs[:OBS_SIZE], theta)
        return jnp.concatenate([f, goal_input(g, params)])

    def features(obs, aim=None):
        obs = jnp.asarray(obs, jnp.float32)
        flat = obs.reshape(-1, obs.shape[-1])
        if kind == "learned_aim":
            if aim is None:
                raise ValueError("features 'learned_aim' take the learned aim (aim=...)")
            out = jax.vmap(one)(flat, jnp.asarray(aim, jnp.float32).reshape(-1))
        else:
            out = jax.vmap(lambda o: one(o, None))(flat)
        return out.reshape(obs.shape[:-1] + (-1,))

    return features


def aim_input(obs, params: EnvParams) -> jax.Array:
    """The aim network's input of observations [..., 10]: the scaled puck, the goal input."""
    return jnp.concatenate([learned_aim.puck_input(obs[..., :OBS_SIZE], params),
                            goal_input(obs[..., OBS_SIZE:], params)], -1)


def puck_goal_input(pucks, gs, params: EnvParams) -> jax.Array:
    """`aim_input` of pucks [..., 2] at rest and goals [..., 2] (all the aim network reads)."""
    return jnp.concatenate([learned_aim.scaled_pucks(pucks, params), goal_input(gs, params)], -1)


def goal_aim_net(symmetric: bool = False, name: str | None = None) -> learned_aim.AimNet:
    """The goal-conditioned aim network: AimNet on `aim_input`, mirror-equivariant where
    `symmetric` (TrainConfig.aim_symmetric)."""
    return learned_aim.AimNet(symmetric=bool(symmetric), input_mirror=AIM_INPUT_MIRROR,
                              name=name)


def learned_skill_aim(net_out, goal) -> jax.Array:
    """The aim of the goal's skill from AimNet's (logits, angles [..., 3])."""
    _, angles = net_out
    return jnp.take_along_axis(angles, skill_of(goal[..., 1])[..., None], axis=-1)[..., 0]


def fitted_goal_aim(aim_params, pucks, gs, params: EnvParams, symmetric: bool = False):
    """The fitted goal-conditioned aim (`fit_goal_aim`'s weights) at pucks [..., 2] towards
    goals [..., 2]: the angle of each goal's skill (learned_aim.fitted_aim's, for a goal run)."""
    out = goal_aim_net(symmetric).apply({"params": aim_params},
                                        puck_goal_input(pucks, gs, params))
    return learned_skill_aim(out, gs)


class GoalQNetwork(nn.Module):
    """Q(s, g, .) on observations [..., 10]: the goal features, with `learned` the frozen aim
    network's aim of the goal's skill handed in."""

    features: Callable
    env_params: EnvParams
    learned: bool
    hidden: Sequence[int] = (256, 256)
    num_actions: int = 25
    layer_norm: bool = False
    aim_symmetric: bool = False

    @nn.compact
    def __call__(self, obs: jax.Array) -> jax.Array:
        obs = jnp.asarray(obs, jnp.float32)
        theta = None
        if self.learned:
            out = goal_aim_net(self.aim_symmetric, name="aim")(aim_input(obs, self.env_params))
            theta = jax.lax.stop_gradient(learned_skill_aim(out, obs[..., OBS_SIZE:]))
        x = self.features(obs, theta)
        return QNetwork(self.hidden, self.num_actions, self.layer_norm, name="q")(x)


def make_goal_q_network(config, params: GoalParams):
    """(net, q_values(params, obs[..., 10])) of a goal run (gdqn.make_q_network's)."""
    env_params = params.env
    net = GoalQNetwork(features=goal_features(config.network.features, env_params),
                       env_params=env_params, learned=config.network.features == "learned_aim",
                       hidden=tuple(config.network.hidden),
                       aim_symmetric=bool(config.network.aim_symmetric))
    return net, net.apply


def sample_pucks_and_goals(key, n: int, params: EnvParams):
    """n pucks from the spawn box and n goals, each skill alike, y_g uniform over the band."""
    k_puck, k_goal = jax.random.split(key)
    pucks = learned_aim.spawn_pucks(k_puck, n, params)
    dist = goals.goal_distribution(params, "uniform")
    gs = jax.vmap(goals.sample_goal, in_axes=(0, None))(jax.random.split(k_goal, n), dist)
    return pucks, gs


def fit_goal_aim(key, aim_params, params: EnvParams, goal_bonus: float = 0.0,
                 symmetric: bool = False, reward=goals.SKILL_REWARD):
    """AimNet's weights fitted to the skill teacher's aim (`aimed.skill_aim` under each goal and
    the reward setting `reward`) on FIT_PUCKS pucks and goals (`sample_pucks_and_goals`), as
    `learned_aim.fit_aim` fits the striker's: the squared error of the goal skill's angle (the
    skill is the goal's, no mode to learn). `symmetric`: the network's (`goal_aim_net`)."""
    data_key, batch_key = jax.random.split(key)
    n = learned_aim.FIT_PUCKS
    pucks, gs = sample_pucks_and_goals(data_key, n, params)
    theta = jax.vmap(lambda p, g: aimed.skill_aim(p, with_goal(params, g, reward), goal_bonus))(
        pucks, gs)
    x = puck_goal_input(pucks, gs, params)
    net = goal_aim_net(symmetric)

    def loss(w, i):
        err = learned_skill_aim(net.apply({"params": w}, x[i]), gs[i]) - theta[i]
        return jnp.mean(err**2)

    return learned_aim.adam_fit(batch_key, aim_params, loss, learned_aim.FIT_STEPS, n)


def search_aim(config, params: GoalParams) -> Callable:
    """(GoalState) -> the skill teacher's aim for the table's puck and goal."""
    bonus = float(config.guidance.aim_goal_bonus)
    return lambda state: aimed.skill_aim(
        state.env.puck_pos, with_goal(params.env, state.goal, params.reward), bonus)


def guide_action(config, env, params: GoalParams) -> Callable:
    """The guide's action(state, plan, aim) of a goal run: the skill teacher of the table's
    goal ("aimed"), or the paper's teacher, which heads for the puck whatever the goal."""
    if config.guidance.teacher == "aimed":
        bonus = float(config.guidance.aim_goal_bonus)
        return lambda state, plan, aim=None: skill.skill_teacher_action(
            state.env, with_goal(params.env, state.goal, params.reward), bonus, aim)
    return lambda state, plan, aim=None: skill.goal_paper_teacher_action(state, params)
