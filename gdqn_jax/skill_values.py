"""The high-level skill chooser of a goal run, and the value head that lets it choose without a
simulator.

`choose_skill(policy, obs)` picks, of 15 candidate goals (3 skills x 5 targets over the goal
mouth), the one the run's value head predicts will pay the most from the observation. The value
head is fitted once after training, from the striker's own returns, and kept beside its
checkpoint: pucks drawn from the spawn box (never the layout sets), the greedy episode from each
puck's reset towards each candidate goal flown and scored by the striking env's reward
(`skill_return`). The default head, a memory (`SkillMemory`), keeps those flights and predicts a
puck's returns as the mean of its 16 nearest flown pucks'; the other (`SkillValues`, kind
"net") is a small network regressing them. At decision time the chooser needs the observation,
the striker's network and its head, no env step (`tests/agents/test_chooser.py` reads it from
the program).

    gdqn-jax skill-values runs/skills        # fits and writes the run's value head
    policy = load_policy("runs/skills")      # policy.skill_values: the head, where fitted
    goal = choose_skill(policy, obs)

Two reference choosers: value="rollout" simulates the greedy episode towards every goal at
decision time (what a robot's high-level agent cannot do), and value="q" ranks goals by
max_a Q(s, g, a), which for a DAgger-trained network is its confidence, not a return.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import flax.linen as nn
import jax
import jax.numpy as jnp
import numpy as np
from flax import serialization, struct

from gdqn_jax import runs
from gdqn_jax.agents.learned_aim import AIM_HIDDEN, adam_fit, puck_input, scaled_pucks, spawn_pucks
from gdqn_jax.env.goals import ANY_PATH, SKILL_BANK, scoring_band, with_goal
from gdqn_jax.env.state import state_at, state_from_obs
from gdqn_jax.env.strike import StrikeEnv

# The value head's two kinds (docs/skills-results.md, "The value head"): "memory", the default,
# keeps every flown puck's returns and predicts a puck's as the mean of its MEMORY_K nearest
# flown pucks' (the returns are rough in the puck: which goal pays is a property of the single
# puck more than of its neighbourhood, and a smooth network fits them as a mean of a wide
# neighbourhood); "net", a small network regressing them.
VALUE_KINDS = ("memory", "net")
# Pucks flown towards every candidate goal by the memory: 131,072 rather than 32,768 lifts the
# mean validation chooser of seeds 0 and 1 from 0.9998 to 1.0056 of the direct-only striker
# (docs/skills-results.md, "A denser memory"); 8-11 minutes of flights on one core.
MEMORY_PUCKS = 131072
MEMORY_K = 16  # neighbours averaged (chosen on the validation layouts over 1, 4, 16, 64)
VALUE_PUCKS = 8192  # pucks flown by the net (2048: 3 less on validation)
VALUE_STEPS = 4000  # Adam steps of the regression (learned_aim.adam_fit's minibatches and rate)
VALUE_SCALE = 100.0  # the network's output unit, in return
FLY_BATCH = 16  # pucks per lax.map step of the flights
CHOOSER_VALUES = ("fitted", "rollout", "q")
VALUES_FORMAT = 2


def candidate_goals(env_params, num_targets: int = 5) -> jax.Array:
    """[3 num_targets, 2] goals: each skill at num_targets targets evenly over the scoring band."""
    if not isinstance(num_targets, int) or num_targets < 1:
        raise ValueError(f"num_targets = {num_targets!r}: must be an integer >= 1")
    band = scoring_band(env_params)
    ys = np.linspace(-band, band, num_targets) if num_targets > 1 else np.zeros(1)
    return jnp.asarray([[y, b] for b in SKILL_BANK for y in ys], jnp.float32)


def skill_return(policy, obs, goal, reward_goal=None) -> jax.Array:
    """The return of the greedy policy's episode towards `goal` from the state of observation
    obs [8] (the env is deterministic: the greedy policy's value there), simulated over the
    episode cap and scored against `reward_goal` under the run's reward setting (default: the
    striking env's own reward, direct at y_g = 0 whatever the path). Pure and jittable."""
    params = policy.env_params.env
    goal = jnp.asarray(goal, jnp.float32)
    scored = (with_goal(params, jnp.zeros(2), ANY_PATH) if reward_goal is None
              else with_goal(params, reward_goal, policy.env_params.reward))
    env = StrikeEnv()

    def body(carry, _):
        state, o, done, ret = carry
        a = policy.act_fn(policy.params, jnp.concatenate([o, goal]))
        o2, state2, r, term, trunc, _ = env.step(None, state, a, scored)
        return (state2, o2, done | term | trunc, ret + jnp.where(done, 0.0, r)), None

    obs = jnp.asarray(obs, jnp.float32)
    init = (state_from_obs(obs), obs, jnp.bool_(False), jnp.float32(0.0))
    (_, _, _, ret), _ = jax.lax.scan(body, init, None,
                                     length=int(params.max_steps_in_episode))
    return ret


class SkillValueNet(nn.Module):
    """Scaled puck position [..., 2] -> the predicted return [..., G] towards each of G goals,
    in units of VALUE_SCALE."""

    num_goals: int
    hidden: Sequence[int] = AIM_HIDDEN

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for size in self.hidden:
            x = nn.relu(nn.Dense(size)(x))
        return nn.Dense(self.num_goals)(x)


@struct.dataclass
class SkillValues:
    """A fitted value head of the "net" kind: the network's weights and the candidate goals
    [G, 2] it scores."""

    params: dict
    goals: jax.Array

    def returns(self, obs: jax.Array, params) -> jax.Array:
        """[..., G]: the predicted returns towards each goal from the observations' pucks
        [..., 8] (`params`: the striking env's EnvParams, for the spawn box's scale)."""
        net = SkillValueNet(int(self.goals.shape[0]))
        return net.apply({"params": self.params}, puck_input(obs, params)) * VALUE_SCALE


@struct.dataclass
class SkillMemory:
    """A fitted value head of the "memory" kind: the flown pucks (scaled to the spawn box,
    [N, 2]), their returns towards each candidate goal [N, G], the goals [G, 2]; a puck's
    predicted returns are the mean of its k nearest flown pucks' (k static)."""

    pucks: jax.Array
    table: jax.Array
    goals: jax.Array
    k: int = struct.field(pytree_node=False, default=MEMORY_K)

    def returns(self, obs: jax.Array, params) -> jax.Array:
        """[..., G]: the predicted returns towards each goal from the observations' pucks
        [..., 8] (`params`: the striking env's EnvParams, for the spawn box's scale)."""
        x = puck_input(obs, params)

        def one(p):
            _, idx = jax.lax.top_k(-jnp.sum((self.pucks - p) ** 2, -1), self.k)
            return jnp.mean(self.table[idx], axis=0)

        flat = x.reshape(-1, 2)
        return jax.vmap(one)(flat).reshape(x.shape[:-1] + (self.table.shape[-1],))


def choose_skill(policy, obs, candidates=None, value: str | None = None,
                 values=None) -> jax.Array:
    """The goal [y_g, bank] a goal run's policy should strike for from observation obs [8] (the
    paper's, no goal). Pure and jittable in obs.

    value None (the default) or "fitted": the value head's choice, `values` or else the run's
    own (`policy.skill_values`, written by `gdqn-jax skill-values DIR`); no env step. It scores
    the goals it was fitted on (`candidates` must be None). "rollout": the greedy episode
    simulated towards each candidate (default `candidate_goals`) and scored by the striking
    env's reward (`skill_return`); it needs the simulator at decision time. "q": the highest
    max_a Q(s, g, a), the network's own. ValueError naming what is wrong."""
    if not hasattr(policy.env_params, "goals"):
        raise ValueError("choose_skill: this run was not trained with goals (TrainConfig.goals)")
    value = "fitted" if value is None else value
    if value not in CHOOSER_VALUES:
        raise ValueError(f"choose_skill: value {value!r} must be one of {list(CHOOSER_VALUES)}")
    obs = jnp.asarray(obs, jnp.float32)
    if value == "fitted":
        values = getattr(policy, "skill_values", None) if values is None else values
        if values is None:
            raise ValueError("choose_skill: this policy has no value head; fit it with "
                             "`gdqn-jax skill-values RUN` (or fit_skill_values), or choose "
                             "with value='rollout' or 'q'")
        if candidates is not None:
            raise ValueError("choose_skill: the value head scores the goals it was fitted on "
                             "(values.goals); leave candidates None")
        return values.goals[jnp.argmax(values.returns(obs, policy.env_params.env))]
    if values is not None:
        raise ValueError(f"choose_skill: values= is the value head's; value {value!r} does not "
                         f"take it")
    goals = candidate_goals(policy.env_params.env) if candidates is None else jnp.asarray(
        candidates, jnp.float32)
    if value == "rollout":
        scores = jax.vmap(lambda g: skill_return(policy, obs, g))(goals)
    else:
        both = jnp.concatenate([jnp.broadcast_to(obs, (goals.shape[0], obs.shape[-1])), goals],
                               -1)
        scores = jnp.max(policy.q_fn(policy.params, both), axis=-1)
    return goals[jnp.argmax(scores)]


def reset_observation(puck: jax.Array, params) -> jax.Array:
    """The observation [8] of a reset with the puck at `puck` (the mallet at home)."""
    return StrikeEnv().observation(state_at(params, puck))


def flown_skill_returns(policy, pucks: jax.Array, goals: jax.Array) -> jax.Array:
    """[N, G]: the greedy episode's return from each puck's reset [N, 2] towards each goal
    [G, 2], scored by the striking env's reward (`skill_return`)."""
    params = policy.env_params.env

    def one(puck):
        obs = reset_observation(puck, params)
        return jax.vmap(lambda g: skill_return(policy, obs, g))(goals)

    return jax.lax.map(one, pucks, batch_size=FLY_BATCH)


def default_pucks(kind: str) -> int:
    """The pucks a value head of that kind flies by default."""
    return MEMORY_PUCKS if kind == "memory" else VALUE_PUCKS


def fit_skill_values(policy, key: jax.Array, goals=None, num_pucks: int | None = None,
                     steps: int = VALUE_STEPS, kind: str = "memory", k: int = MEMORY_K):
    """The value head of a goal run's policy: `num_pucks` pucks drawn from the spawn box (key;
    default MEMORY_PUCKS for the memory, VALUE_PUCKS for the net), each flown towards every
    candidate goal (default `candidate_goals`). Kind "memory" (SkillMemory) keeps the flights
    and averages a puck's `k` nearest; "net" (SkillValues) fits a SkillValueNet to them by mean
    squared error (`steps` Adam steps). ValueError naming what is wrong: a run without goals, an
    unknown kind, a count below 1."""
    if not hasattr(policy.env_params, "goals"):
        raise ValueError("fit_skill_values: this run was not trained with goals "
                         "(TrainConfig.goals)")
    if kind not in VALUE_KINDS:
        raise ValueError(f"fit_skill_values: kind {kind!r} must be one of {list(VALUE_KINDS)}")
    num_pucks = default_pucks(kind) if num_pucks is None else num_pucks
    for name, value in (("num_pucks", num_pucks), ("steps", steps), ("k", k)):
        if not isinstance(value, int) or isinstance(value, bool) or value < 1:
            raise ValueError(f"fit_skill_values: {name} = {value!r}: must be an integer >= 1")
    if kind == "memory" and k > num_pucks:
        raise ValueError(f"fit_skill_values: k = {k} exceeds the {num_pucks} pucks flown")
    params = policy.env_params.env
    goals = candidate_goals(params) if goals is None else jnp.asarray(goals, jnp.float32)
    puck_key, init_key, batch_key = jax.random.split(key, 3)
    pucks = spawn_pucks(puck_key, num_pucks, params)
    flown = jax.jit(lambda p, g: flown_skill_returns(policy, p, g))(pucks, goals)
    x = scaled_pucks(pucks, params)
    if kind == "memory":
        return SkillMemory(pucks=x, table=flown, goals=goals, k=k)
    target = flown / VALUE_SCALE
    net = SkillValueNet(int(goals.shape[0]))

    def loss(w, i):
        return jnp.mean((net.apply({"params": w}, x[i]) - target[i]) ** 2)

    weights = net.init(init_key, x[:1])["params"]
    weights = jax.jit(lambda k, w: adam_fit(k, w, loss, steps, num_pucks))(batch_key, weights)
    return SkillValues(params=weights, goals=goals)


# ----------------------------------------------------------------------------------------------
# the value head beside its run's checkpoint


def values_path(folder: Path | str, point: int, seed: int) -> Path:
    """Where the value head of one element of a run folder is kept."""
    return Path(folder) / f"skill_values-point{int(point)}-seed{int(seed)}.msgpack"


def save_skill_values(values, policy, meta: dict) -> Path:
    """Write the value head (SkillMemory or SkillValues) of `policy` (a load_policy of a run
    folder) beside its checkpoint, with the checkpoint's env step (a head fitted to an earlier
    checkpoint is refused when read) and `meta` (how it was fitted). Written whole or not at
    all."""
    record = {"format": VALUES_FORMAT, "env_steps": int(policy.env_steps), "meta": dict(meta),
              "goals": np.asarray(values.goals)}
    if isinstance(values, SkillMemory):
        record.update(kind="memory", k=int(values.k), pucks=np.asarray(values.pucks),
                      table=np.asarray(values.table))
    else:
        record.update(kind="net", params=jax.device_get(values.params))
    path = values_path(policy.folder, policy.point, policy.seed)
    runs.atomic_write_bytes(path, serialization.msgpack_serialize(record))
    return path


def read_skill_values(folder: Path | str, point: int, seed: int, env_steps: int):
    """The value head kept for one element of a run folder, or None where none was fitted.
    RunFolderError where it is unreadable or was fitted to another checkpoint."""
    path = values_path(folder, point, seed)
    if not path.is_file():
        return None
    try:
        record = serialization.msgpack_restore(path.read_bytes())
    except Exception as err:  # msgpack raises several kinds on a damaged file
        raise runs.RunFolderError(f"{path}: not a value head file ({err})") from None
    if not isinstance(record, dict) or record.get("format") != VALUES_FORMAT:
        raise runs.RunFolderError(f"{path}: not a value head file of format {VALUES_FORMAT}")
    if int(record["env_steps"]) != int(env_steps):
        raise runs.RunFolderError(
            f"{path}: fitted to the checkpoint at env step {int(record['env_steps'])}, but the "
            f"run's is at {int(env_steps)}; fit it again with `gdqn-jax skill-values {folder}`")
    goals = jnp.asarray(record["goals"], jnp.float32)
    if record.get("kind") == "memory":
        return SkillMemory(pucks=jnp.asarray(record["pucks"], jnp.float32),
                           table=jnp.asarray(record["table"], jnp.float32), goals=goals,
                           k=int(record["k"]))
    return SkillValues(params=jax.tree.map(jnp.asarray, record["params"]), goals=goals)
