"""What every algorithm shares: the static run config, the trainer bundle the runner drives, the
per-chunk metrics and the helpers that summarise a chunk and run a whole training run.

`TrainConfig` is flat, so that `--set NAME=VALUE` and a run folder's `config.json` name each
setting once, and it reads as five small frozen groups (`config.loop`, `config.replay`,
`config.network`, `config.guidance`, `config.evaluation`), each validated on its own.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import chex
import jax
import jax.numpy as jnp

from gdqn_jax.agents.features import FEATURES
from gdqn_jax.agents.learned_aim import AIM_HIDDEN, FIT_PUCKS, FIT_STEPS
from gdqn_jax.env import EnvParams
from gdqn_jax.teachers.aimed import AIM_MARGIN, AIM_SEARCHES, margin_ok

TEACHERS = ("paper", "aimed", "oracle")
# DQfD's large-margin loss towards the teacher's action: "off"; "guided": on the teacher's own
# steps; "every": on every step, by the teacher's label of the learner's own states too (as in
# DAgger). Old config files and `--set` give them as 0, 1 and 2.
IMITATION = ("off", "guided", "every")


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """The training loop: its length, its tables and how often it learns."""

    total_steps: int
    chunk_steps: int
    num_envs: int  # tables stepped together; N transitions stored per scan step
    updates_per_step: int  # gradient steps per scan step (of num_envs env steps)
    learning_starts: int  # env steps stored before the first update
    learning_starts_episodes: int  # also wait for this many finished episodes (authors: 5)
    target_unit: str  # what the target period counts: "updates" or "episodes"


@dataclasses.dataclass(frozen=True)
class ReplayConfig:
    buffer_size: int
    batch_size: int
    n_step: int  # n-step targets (1: the paper's one-step double-DQN target)


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    """The Q-network, its input and its TD loss."""

    hidden: tuple[int, ...]
    layer_norm: bool
    features: str  # "raw", "geom", "line", "aim" or "advice" (gdqn_jax.agents.features)
    huber_delta: float  # > 0: a Huber TD loss with this delta (0: the paper's squared)
    # features="learned_aim" only: the aim network (`learned_aim.AimNet`, three hidden layers
    # of aim_width), its fit to the teacher's aim (`learned_aim.fit_aim`: aim_fit_pucks
    # labelled pucks, aim_fit_steps Adam steps), and whether it is built equivariant under the
    # table's mirror y -> -y (docs/learning-study.md, round 9)
    aim_width: int
    aim_fit_pucks: int
    aim_fit_steps: int
    aim_symmetric: bool


@dataclasses.dataclass(frozen=True)
class GuidanceConfig:
    """Who guides the guided episodes, and how the learner imitates it."""

    teacher: str  # "paper" (Section 4.5), "aimed" or "oracle"
    imitation: str  # one of IMITATION
    # the imitation loss: DQfD's large margin ("margin") or behaviour cloning's cross-entropy
    # with the Q-values as logits ("ce")
    demo_loss: str
    # The aimed teacher and the aim features prefer a goal to a harder near miss worth up to this
    # much more return (0: the env's reward alone; 100: a goal from every layout it can score).
    aim_goal_bonus: float
    # How the aimed teacher and the aim features search the aim (`gdqn_jax.teachers.aimed.aim`):
    # "grid" (coarse, then fine around the best) or "modes" (fine around each strike mode's
    # best, so that the aim is a piecewise smooth function of the puck).
    aim_search: str
    # The search's margin (rad): each candidate normal is scored by its worst score within
    # +-aim_margin (`aimed.AIM_MARGIN`, 0.012, by default; docs/learning-study.md, round 8).
    aim_margin: float
    # features="learned_aim" only: after the aim network's fit, an offset network learns to turn
    # its aim where the teacher's controller, flying it through the env, strikes better
    # (`learned_aim.fit_offset`); the teacher then flies the refined aim and the Q-network sees
    # its plan (docs/learning-study.md, round 7).
    aim_refine: bool
    # The margin loss only where the target network values the teacher's action above the
    # learner's own greedy one (`losses.q_filter`).
    q_filter: bool
    # The teacher plays the first steps of every learner episode, fewer as the learner holds
    # up (`gdqn.JumpStart`, with the jump_* hyper-parameters).
    jump_start: bool


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    num_eval_layouts: int
    eval_seed: int  # the fixed evaluation layouts are the same for every seed
    # > 0: every evaluation also plays the first V validation layouts (oracle.results
    # .validation_layouts), for a validation curve to choose settings and run lengths on
    num_validation_layouts: int


@dataclasses.dataclass(frozen=True)
class TaskConfig:
    # "" : the striking env of the paper; else the goal-conditioned task (env/goals.py) with
    # this goal distribution, as `goals.parse_goals` spells it ("uniform", "skill:bank_plus")
    goals: str
    # A goal run's hindsight relabelling (HER): the fraction of sampled windows that end in
    # their episode's strike whose goal is set to the goal that strike achieved (0: off)
    her_prob: float
    # A goal run's mirror augmentation: the fraction of sampled rows turned over y -> -y (the
    # observations, the goal, the action and the teacher's label; agents.skills.mirror_rows)
    mirror_prob: float


GROUPS = {"task": TaskConfig, "loop": LoopConfig, "replay": ReplayConfig, "network": NetworkConfig,
          "guidance": GuidanceConfig, "evaluation": EvalConfig}


def _imitation_name(value) -> Any:
    """The mode's name for its old number (0/1/2, or a bool from the first versions)."""
    if isinstance(value, bool):
        return IMITATION[int(value)]
    if isinstance(value, int) and 0 <= value < len(IMITATION):
        return IMITATION[value]
    if isinstance(value, str) and value.strip() in ("0", "1", "2"):
        return IMITATION[int(value)]
    return value  # validate() names anything else


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    """Static settings: shapes, loop lengths and switches that change the compiled program."""

    algo: str = "gdqn"
    preset: str = "paper"
    total_steps: int = 300_000
    chunk_steps: int = 10_000
    buffer_size: int = 200_000
    batch_size: int = 64
    hidden: tuple[int, ...] = (100, 100, 40)
    learning_starts: int = 1_000
    target_unit: str = "updates"
    learning_starts_episodes: int = 0
    num_envs: int = 1
    updates_per_step: int = 1
    n_step: int = 1
    teacher: str = "paper"
    imitation: str = "off"
    demo_loss: str = "margin"
    layer_norm: bool = False
    huber_delta: float = 0.0
    features: str = "raw"
    aim_goal_bonus: float = 0.0
    aim_search: str = "grid"
    aim_margin: float = AIM_MARGIN
    aim_refine: bool = False
    aim_width: int = AIM_HIDDEN[0]
    aim_fit_pucks: int = FIT_PUCKS
    aim_fit_steps: int = FIT_STEPS
    aim_symmetric: bool = False
    q_filter: bool = False
    jump_start: bool = False
    num_eval_layouts: int = 256
    eval_seed: int = 2024
    num_validation_layouts: int = 0
    env_overrides: tuple[tuple[str, float], ...] = ()
    goals: str = ""
    her_prob: float = 0.0
    mirror_prob: float = 0.0

    def __post_init__(self):
        object.__setattr__(self, "imitation", _imitation_name(self.imitation))

    def group(self, name: str):
        """The settings of one group (a key of GROUPS) as its frozen dataclass."""
        cls = GROUPS[name]
        return cls(**{f.name: getattr(self, f.name) for f in dataclasses.fields(cls)})

    task = property(lambda self: self.group("task"))
    loop = property(lambda self: self.group("loop"))
    replay = property(lambda self: self.group("replay"))
    network = property(lambda self: self.group("network"))
    guidance = property(lambda self: self.group("guidance"))
    evaluation = property(lambda self: self.group("evaluation"))

    def validate(self) -> TrainConfig:
        def need(cond, name, what):
            if not cond:
                raise ValueError(f"TrainConfig.{name} = {getattr(self, name)!r}: {what}")

        def positive(*names):
            for name in names:
                value = getattr(self, name)
                need(isinstance(value, int) and not isinstance(value, bool) and value > 0, name,
                     "must be a positive integer")

        def number(name, what):
            value = getattr(self, name)
            need(isinstance(value, int | float) and not isinstance(value, bool) and value >= 0,
                 name, what)

        need(self.algo in ("gdqn", "ddqn", "ddpg"), "algo", "choose 'gdqn', 'ddqn' or 'ddpg'")
        # the loop
        positive("total_steps", "chunk_steps", "num_envs", "updates_per_step")
        need(self.total_steps % self.chunk_steps == 0, "total_steps",
             f"must be a multiple of chunk_steps ({self.chunk_steps})")
        need(self.chunk_steps % self.num_envs == 0, "chunk_steps",
             f"must be a multiple of num_envs ({self.num_envs}): a chunk counts every table's "
             "env steps")
        need(isinstance(self.learning_starts_episodes, int)
             and self.learning_starts_episodes >= 0, "learning_starts_episodes",
             "must be a non-negative integer")
        need(self.target_unit in ("updates", "episodes"), "target_unit",
             "choose 'updates' or 'episodes'")
        # the replay buffer
        positive("buffer_size", "batch_size", "n_step")
        need(self.buffer_size % self.num_envs == 0, "buffer_size",
             f"must be a multiple of num_envs ({self.num_envs}), so each table keeps its slots")
        need(self.batch_size <= self.buffer_size, "batch_size", "larger than the buffer")
        need(isinstance(self.learning_starts, int) and self.learning_starts >= self.batch_size,
             "learning_starts", f"must be an integer >= batch_size ({self.batch_size})")
        reach = (self.n_step - 1) * self.num_envs
        need(self.learning_starts > reach, "learning_starts",
             f"must exceed (n_step - 1) * num_envs = {reach}, so full n-step windows exist")
        need(self.buffer_size > reach, "buffer_size",
             f"must exceed (n_step - 1) * num_envs = {reach}")
        # the network
        need(len(self.hidden) > 0 and all(int(h) > 0 for h in self.hidden), "hidden",
             "hidden sizes must be positive")
        need(self.layer_norm in (False, True, 0, 1), "layer_norm", "must be 0 or 1")
        number("huber_delta", "must be a non-negative number (0: squared loss)")
        need(self.features in FEATURES, "features", f"choose one of {list(FEATURES)}")
        # the guidance
        need(self.teacher in TEACHERS, "teacher", f"choose one of {list(TEACHERS)}")
        need(self.imitation in IMITATION, "imitation",
             "must be 0 or 'off', 1 or 'guided' (the teacher's own steps), or 2 or 'every' "
             "(every step)")
        number("aim_goal_bonus", "must be a non-negative number")
        need(self.aim_search in AIM_SEARCHES, "aim_search",
             f"choose one of {list(AIM_SEARCHES)}")
        need(margin_ok(self.aim_margin), "aim_margin", "must be a positive number of radians")
        need(self.aim_refine in (False, True, 0, 1), "aim_refine", "must be 0 or 1")
        need(not self.aim_refine or (self.features == "learned_aim" and self.teacher == "aimed"
                                     and not self.goals), "aim_refine",
             "refines the learned aim of the striking env: set features=learned_aim and "
             "teacher=aimed (and no goals)")
        positive("aim_width", "aim_fit_pucks", "aim_fit_steps")
        need(self.aim_symmetric in (False, True, 0, 1), "aim_symmetric", "must be 0 or 1")
        for name, plain in (("aim_width", AIM_HIDDEN[0]), ("aim_fit_pucks", FIT_PUCKS),
                            ("aim_fit_steps", FIT_STEPS)):
            need(getattr(self, name) == plain or (self.features == "learned_aim"
                                                  and not self.goals), name,
                 "shapes the learned aim of the striking env: set features=learned_aim (and "
                 "no goals)")
        need(not self.aim_symmetric or self.features == "learned_aim", "aim_symmetric",
             "makes the learned aim mirror-symmetric: set features=learned_aim")
        need(self.q_filter in (False, True, 0, 1), "q_filter", "must be 0 or 1")
        need(self.demo_loss in ("margin", "ce"), "demo_loss",
             "choose 'margin' (DQfD's) or 'ce' (cross-entropy, the Q-values as logits)")
        need(not self.q_filter or self.imitation != "off", "q_filter",
             "filters the margin loss: set imitation to 'guided' or 'every' too")
        need(self.jump_start in (False, True, 0, 1), "jump_start", "must be 0 or 1")
        # the evaluation
        positive("num_eval_layouts")
        need(isinstance(self.num_validation_layouts, int)
             and 0 <= self.num_validation_layouts <= 256, "num_validation_layouts",
             "must be an integer in [0, 256] (0: no validation curve)")
        # the task
        need(isinstance(self.goals, str), "goals", "must be a goal distribution's spelling")
        if self.goals:
            from gdqn_jax.agents.skills import GOAL_FEATURES
            from gdqn_jax.env.goals import parse_goals
            from gdqn_jax.env.params import make_params

            try:
                parse_goals(self.goals, make_params(self.preset, **dict(self.env_overrides)))
            except ValueError as err:
                need(False, "goals", str(err))
            need(self.algo != "ddpg", "goals", "the goal-conditioned task trains GDQN or DDQN")
            need(self.features in GOAL_FEATURES, "features",
                 f"a goal-conditioned run takes one of {list(GOAL_FEATURES)}")
            need(self.teacher in ("paper", "aimed"), "teacher",
                 "a goal-conditioned run is guided by 'aimed' (the skill teacher) or 'paper'")
        need(isinstance(self.her_prob, int | float) and not isinstance(self.her_prob, bool)
             and 0.0 <= self.her_prob <= 1.0, "her_prob", "a fraction must lie in [0, 1]")
        need(not self.her_prob or bool(self.goals), "her_prob",
             "hindsight relabelling needs a goal-conditioned run (set goals too)")
        need(isinstance(self.mirror_prob, int | float) and not isinstance(self.mirror_prob, bool)
             and 0.0 <= self.mirror_prob <= 1.0, "mirror_prob", "a fraction must lie in [0, 1]")
        need(not self.mirror_prob or bool(self.goals), "mirror_prob",
             "the mirror augmentation needs a goal-conditioned run (set goals too)")
        if self.algo == "ddpg":  # continuous actions: no grid, no teacher, one table
            for name, plain in (("num_envs", 1), ("updates_per_step", 1), ("n_step", 1),
                                ("teacher", "paper"), ("learning_starts_episodes", 0),
                                ("imitation", "off"), ("layer_norm", False),
                                ("huber_delta", 0.0), ("features", "raw"),
                                ("aim_goal_bonus", 0.0), ("aim_search", "grid"),
                                ("aim_margin", AIM_MARGIN),
                                ("aim_refine", False), ("q_filter", False),
                                ("jump_start", False)):
                need(getattr(self, name) == plain, name, f"DDPG supports only {plain!r}")
        return self

    @property
    def num_chunks(self) -> int:
        return self.total_steps // self.chunk_steps

    @property
    def scan_steps(self) -> int:
        """Scan steps per chunk: each steps every table once."""
        return self.chunk_steps // self.num_envs


def make_env(config: TrainConfig):
    """(env, env_params) of a run: the striking env and its EnvParams, or with `goals` the
    goal-conditioned env and its GoalParams."""
    from gdqn_jax.env.goals import GoalParams, GoalStrikeEnv, parse_goals
    from gdqn_jax.env.params import make_params
    from gdqn_jax.env.strike import StrikeEnv

    params = make_params(config.preset, **dict(config.env_overrides))
    if not config.goals:
        return StrikeEnv(config.preset), params
    return GoalStrikeEnv(config.preset), GoalParams(env=params,
                                                    goals=parse_goals(config.goals, params))


def check_point(config: TrainConfig, point: dict) -> None:
    """A sweep point's hyper-parameters against the static settings they need (ValueError
    naming the one that is off): each is valid alone (`make_hparams`), not with every config."""
    if point.get("distill_steps", 0) and config.imitation == "off":
        raise ValueError("HParams.distill_steps: a distillation phase learns the teacher's "
                         "labels; it needs imitation=every (or guided)")


class ChunkMetrics(NamedTuple):
    """Per-chunk summaries (means over the chunk), all determined by the seed."""

    episodes: jax.Array  # finished in this chunk
    train_return: jax.Array  # mean return of the episodes finished (NaN-free: 0 if none)
    train_goal_rate: jax.Array
    loss: jax.Array
    first_bad_step: jax.Array  # env step of the first non-finite loss, -1 if none
    epsilon: jax.Array
    target_period: jax.Array
    target_copies: jax.Array


class Trainer(NamedTuple):
    """The compiled pieces of one training run (each for one seed: vmap them)."""

    config: TrainConfig
    env_params: EnvParams
    init: Any  # (key, hparams) -> TrainState
    run_chunk: Any  # (TrainState, hparams) -> (TrainState, ChunkMetrics)
    q_values: Any  # (params, obs[..., 8]) -> Q[..., 25]
    policy: Any  # (params, obs[8]) -> the greedy grid action (int)
    value: Any  # (params, obs[..., 8]) -> max_a Q
    continuous: bool = False  # the policy's actions are grid indices


def tree_select(pred, on_true, on_false):
    """`on_true` where `pred`, else `on_false`, leaf by leaf (both trees already computed)."""
    return jax.tree.map(lambda a, b: jnp.where(pred, a, b), on_true, on_false)


def summarize_chunk(out: dict) -> dict:
    """The algorithm-independent ChunkMetrics fields from a chunk's stacked per-step outputs
    (done, ret, goal, loss, learning, bad, step): means over the episodes finished and the
    updates made, with non-finite losses left out and the env step of the first one recorded."""
    n_done = jnp.sum(out["done"])
    n_learn = jnp.maximum(jnp.sum(out["learning"]), 1)
    first_bad = jnp.where(jnp.any(out["bad"]), out["step"][jnp.argmax(out["bad"])], -1)
    return dict(
        episodes=n_done,
        train_return=jnp.sum(jnp.where(out["done"], out["ret"], 0.0)) / jnp.maximum(n_done, 1),
        train_goal_rate=jnp.sum(out["done"] & out["goal"]) / jnp.maximum(n_done, 1),
        loss=jnp.sum(jnp.where(out["bad"], 0.0, out["loss"])) / n_learn,
        first_bad_step=first_bad.astype(jnp.int32),
    )


def whole_run(trainer: Trainer):
    """`run(key, hparams) -> (TrainState, ChunkMetrics per chunk)`: a trainer's whole run as one
    pure function (chunks under an outer scan), for one seed's hparams (vmap for many)."""

    def run(key, hp):
        chex.assert_rank(jax.tree.leaves(hp), 0)
        ts = trainer.init(key, hp)
        return jax.lax.scan(lambda c, _: trainer.run_chunk(c, hp), ts, None,
                            length=trainer.config.num_chunks)

    return run
