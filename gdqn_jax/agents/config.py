"""The static settings of a training run: `TrainConfig`, six small frozen groups.

    TrainConfig(algo, preset, env_overrides, task=TaskConfig(), loop=LoopConfig(),
                replay=ReplayConfig(), network=NetworkConfig(), guidance=GuidanceConfig(),
                evaluation=EvalConfig())

Each group validates itself (`group.validate()`, a ValueError naming `TrainConfig.GROUP.NAME`);
`TrainConfig.validate` adds the few checks that span groups. Flat names (`num_envs`, `teacher`)
exist only at the boundary: `--set NAME=VALUE`, an option set's JSON and an older run folder's
`config.json` go through `TrainConfig.from_settings` (which also takes `GROUP.NAME`), and
`config.with_settings(...)` changes a few by name. A retired name is refused there with the doc
that holds its figures (`RETIRED`).

This module imports no agent or env code: the choices it checks are spelt here, and
tests/agents/test_config.py checks them against the modules that implement them.
"""

from __future__ import annotations

import dataclasses
from typing import Any

TEACHERS = ("paper", "aimed", "oracle", "intercept", "privileged")
# Which rows carry the teacher's label for the imitation loss: none ("off"), the teacher's own
# steps ("guided"), or every step, by its label of the learner's own states too ("every", as in
# DAgger). Old config files and `--set` give them as 0, 1 and 2.
IMITATION = ("off", "guided", "every")
# The loss a gradient step minimises: the double-DQN TD loss alone, the imitation loss alone
# (a DAgger copy: no TD term is computed), or both. A static choice: one compiled program each.
LOSSES = ("td", "imitation", "td+imitation")
DEMO_LOSSES = ("margin", "ce")
POLICIES = ("greedy", "aim_controller", "guarded")
FEATURES = ("raw", "geom", "line", "learned_aim", "aim", "advice",
            "intercept")  # agents.features.FEATURES
GOAL_FEATURES = ("raw", "geom", "line", "learned_aim")  # agents.skills.GOAL_FEATURES
GOAL_REWARDS = ("skill", "any")  # env.goals.GOAL_REWARDS
AIM_SEARCHES = ("grid", "modes")  # teachers.aimed.AIM_SEARCHES
AIM_MARGIN = 0.012  # teachers.aimed.AIM_MARGIN
AIM_WIDTH = 64  # agents.learned_aim.AIM_HIDDEN[0]
FIT_PUCKS = 16384  # agents.learned_aim.FIT_PUCKS
FIT_STEPS = 4000  # agents.learned_aim.FIT_STEPS
ALGOS = ("gdqn", "ddqn", "ddpg")


def _s(default, meaning: str, **kw):
    """A setting: its default and what it means (for `gdqn-jax settings`)."""
    if isinstance(default, tuple):
        return dataclasses.field(default_factory=lambda: default, metadata={"meaning": meaning})
    return dataclasses.field(default=default, metadata={"meaning": meaning}, **kw)


class _Checks:
    """need/positive/fraction for one group's validate: ValueError naming GROUP.NAME."""

    def __init__(self, group, where: str):
        self.group, self.where = group, where

    def need(self, cond, name, what):
        if not cond:
            raise ValueError(f"TrainConfig.{self.where}.{name} = "
                             f"{getattr(self.group, name)!r}: {what}")

    def integer(self, name, low=1, what="must be a positive integer"):
        value = getattr(self.group, name)
        self.need(isinstance(value, int) and not isinstance(value, bool) and value >= low,
                  name, what)

    def number(self, name, what="must be a non-negative number"):
        value = getattr(self.group, name)
        self.need(isinstance(value, int | float) and not isinstance(value, bool) and value >= 0,
                  name, what)

    def fraction(self, name):
        value = getattr(self.group, name)
        self.need(isinstance(value, int | float) and not isinstance(value, bool)
                  and 0.0 <= value <= 1.0, name, "a fraction must lie in [0, 1]")

    def switch(self, name):
        self.need(getattr(self.group, name) in (False, True, 0, 1), name, "must be 0 or 1")

    def choice(self, name, choices, what=None):
        self.need(getattr(self.group, name) in choices, name,
                  what or f"choose one of {list(choices)}")


@dataclasses.dataclass(frozen=True)
class TaskConfig:
    """What the run learns to do."""

    goals: str = _s("", "'': the paper's striking env; else the goal-conditioned task "
                        "(env/goals.py) with this goal distribution ('uniform', "
                        "'skill:bank_plus')")
    goal_reward: str = _s("skill", "what a goal run's accuracy term pays for: 'skill' (only the "
                                   "goal's path: no side wall first for direct, its own wall "
                                   "first for a bank) or 'any' (the paper's: a direct goal's "
                                   "whatever the path)")
    mirror_prob: float = _s(0.0, "a goal run's mirror augmentation: the fraction of sampled "
                                 "rows turned over y -> -y (agents.skills.mirror_rows)")
    history: bool = _s(False, "the observation ends with the last two commands chosen and the "
                              "mallet's previous velocity (StrikeEnv(history=True)), from which "
                              "the learner can tell the world's delay and gain")

    def validate(self) -> TaskConfig:
        check = _Checks(self, "task")
        check.need(isinstance(self.goals, str), "goals", "must be a goal distribution's spelling")
        check.need(isinstance(self.history, bool), "history", "must be true or false")
        check.choice("goal_reward", GOAL_REWARDS)
        check.need(self.goal_reward == "skill" or bool(self.goals), "goal_reward",
                   "needs a goal-conditioned run (set goals too)")
        check.fraction("mirror_prob")
        check.need(not self.mirror_prob or bool(self.goals), "mirror_prob",
                   "needs a goal-conditioned run (set goals too)")
        return self


@dataclasses.dataclass(frozen=True)
class LoopConfig:
    """The training loop: its length, its tables and how often it learns."""

    total_steps: int = _s(300_000, "env steps of the whole run, every table's counted")
    chunk_steps: int = _s(10_000, "env steps per compiled chunk; the host evaluates, logs "
                                  "and checkpoints between chunks")
    num_envs: int = _s(1, "tables stepped together; N transitions stored per scan step")
    updates_per_step: int = _s(1, "gradient steps per scan step (of num_envs env steps)")
    learning_starts: int = _s(1_000, "env steps stored before the first update")
    learning_starts_episodes: int = _s(0, "also wait for this many finished episodes "
                                          "(the authors: 5)")
    target_unit: str = _s("updates", "what the target period counts: 'updates' or 'episodes'")
    average_rate: float = _s(0.0, "Polyak averaging of the Q-network's weights: each gradient "
                                  "step moves the average this fraction of the way to the "
                                  "online weights, and the run evaluates, checkpoints as its "
                                  "policy and plays the average (0: off, the online weights)")

    def validate(self) -> LoopConfig:
        check = _Checks(self, "loop")
        for name in ("total_steps", "chunk_steps", "num_envs", "updates_per_step",
                     "learning_starts"):
            check.integer(name)
        check.integer("learning_starts_episodes", 0, "must be a non-negative integer")
        check.need(self.total_steps % self.chunk_steps == 0, "total_steps",
                   f"must be a multiple of chunk_steps ({self.chunk_steps})")
        check.need(self.chunk_steps % self.num_envs == 0, "chunk_steps",
                   f"must be a multiple of num_envs ({self.num_envs}): a chunk counts every "
                   "table's env steps")
        check.choice("target_unit", ("updates", "episodes"))
        check.fraction("average_rate")
        return self


@dataclasses.dataclass(frozen=True)
class ReplayConfig:
    """The replay buffer and its minibatches."""

    buffer_size: int = _s(200_000, "transitions the buffer holds, every table's together")
    batch_size: int = _s(64, "transitions per minibatch")
    n_step: int = _s(1, "n-step targets (1: the paper's one-step double-DQN target)")

    def validate(self) -> ReplayConfig:
        check = _Checks(self, "replay")
        for name in ("buffer_size", "batch_size", "n_step"):
            check.integer(name)
        check.need(self.batch_size <= self.buffer_size, "batch_size", "larger than the buffer")
        return self


@dataclasses.dataclass(frozen=True)
class NetworkConfig:
    """The Q-network and its input."""

    hidden: tuple[int, ...] = _s((100, 100, 40), "hidden layer sizes of the Q-network")
    features: str = _s("raw", "the network's input: 'raw' (the observation), 'geom', 'line', "
                              "'learned_aim', 'aim' or 'advice' (gdqn_jax.agents.features)")
    aim_width: int = _s(AIM_WIDTH, "features=learned_aim: the aim network's width (three "
                                   "hidden layers, learned_aim.AimNet)")
    aim_fit_pucks: int = _s(FIT_PUCKS, "features=learned_aim: labelled pucks of the aim "
                                       "network's fit to the teacher's aim")
    aim_fit_steps: int = _s(FIT_STEPS, "features=learned_aim: Adam steps of that fit")
    aim_symmetric: bool = _s(False, "features=learned_aim: the aim network built equivariant "
                                    "under the table's mirror y -> -y")
    policy: str = _s("greedy", "the policy the run ships, and that its evaluations, play and "
                               "load_policy score: 'greedy' (the network's argmax), "
                               "'aim_controller' (features=learned_aim: the aimed teacher's "
                               "controller flying the learned aim) or 'guarded' (the argmax "
                               "over the actions after which full braking still stops short "
                               "of the back wall: agents/guard.py)")

    def validate(self) -> NetworkConfig:
        check = _Checks(self, "network")
        check.need(isinstance(self.hidden, tuple) and len(self.hidden) > 0
                   and all(isinstance(h, int) and h > 0 for h in self.hidden), "hidden",
                   "hidden sizes must be positive integers")
        check.choice("features", FEATURES)
        for name in ("aim_width", "aim_fit_pucks", "aim_fit_steps"):
            check.integer(name)
        check.switch("aim_symmetric")
        check.choice("policy", POLICIES)
        learned = self.features == "learned_aim"
        check.need(self.policy != "aim_controller" or learned, "policy",
                   "flies the learned aim: set features=learned_aim")
        for name, plain in (("aim_width", AIM_WIDTH), ("aim_fit_pucks", FIT_PUCKS),
                            ("aim_fit_steps", FIT_STEPS), ("aim_symmetric", False)):
            check.need(getattr(self, name) == plain or learned, name,
                       "shapes the learned aim: set features=learned_aim")
        return self


@dataclasses.dataclass(frozen=True)
class GuidanceConfig:
    """Who guides the guided episodes, and what the learner learns from it."""

    teacher: str = _s("paper", "the guide of the guided episodes: 'paper' (Section 4.5), "
                               "'aimed', 'oracle' (the shipped plans of the fixed layouts) or "
                               "'intercept' (the aimed strike where a moving puck will be, "
                               "planned from what the learner sees) or 'privileged' (the "
                               "intercepting teacher told the true state and the episode's "
                               "world: for training only)")
    loss: str = _s("td", "what a gradient step minimises: 'td' (the double-DQN loss), "
                         "'imitation' (the imitation loss alone: a DAgger copy, no TD term) "
                         "or 'td+imitation'")
    imitation: str = _s("off", "the rows with the teacher's label: 'off', 'guided' (its own "
                               "steps) or 'every' (every step, as in DAgger); 0, 1, 2 of old")
    demo_loss: str = _s("margin", "the imitation loss: DQfD's large margin ('margin') or "
                                  "cross-entropy with the network's outputs as logits ('ce')")
    aim_goal_bonus: float = _s(0.0, "the aimed teacher and aim features prefer a goal to a "
                                    "harder near miss worth up to this much more return")
    aim_search: str = _s("grid", "the aim's search (teachers.aimed.aim): 'grid' (coarse, then "
                                 "fine) or 'modes' (fine around each strike mode's best)")
    aim_margin: float = _s(AIM_MARGIN, "the search's margin (rad): each normal is scored by "
                                       "its worst score within +-aim_margin")

    def __post_init__(self):
        object.__setattr__(self, "imitation", _imitation_name(self.imitation))

    def validate(self) -> GuidanceConfig:
        check = _Checks(self, "guidance")
        check.choice("teacher", TEACHERS)
        check.choice("imitation", IMITATION,
                     "must be 0 or 'off', 1 or 'guided' (the teacher's own steps), or 2 or "
                     "'every' (every step)")
        check.choice("loss", LOSSES)
        check.need((self.loss == "td") == (self.imitation == "off"), "loss",
                   f"loss={self.loss!r} with imitation={self.imitation!r}: the imitation loss "
                   "needs labelled rows (imitation 'guided' or 'every'), and labelled rows "
                   "need the imitation loss")
        check.choice("demo_loss", DEMO_LOSSES,
                     "choose 'margin' (DQfD's) or 'ce' (cross-entropy, the outputs as logits)")
        check.number("aim_goal_bonus")
        check.choice("aim_search", AIM_SEARCHES)
        check.need(isinstance(self.aim_margin, int | float)
                   and not isinstance(self.aim_margin, bool) and self.aim_margin > 0,
                   "aim_margin", "must be a positive number of radians")
        return self


@dataclasses.dataclass(frozen=True)
class EvalConfig:
    """What each evaluation plays."""

    num_eval_layouts: int = _s(256, "random evaluation layouts")
    eval_seed: int = _s(2024, "the seed of the evaluation layouts (the same for every seed)")
    num_validation_layouts: int = _s(0, "> 0: every evaluation also plays the first V "
                                        "validation layouts, for a validation curve to choose "
                                        "settings and run lengths on")

    def validate(self) -> EvalConfig:
        check = _Checks(self, "evaluation")
        check.integer("num_eval_layouts")
        check.need(isinstance(self.eval_seed, int), "eval_seed", "must be an integer")
        check.integer("num_validation_layouts", 0, "must be an integer in [0, 256] "
                      "(0: no validation curve)")
        check.need(self.num_validation_layouts <= 256, "num_validation_layouts",
                   "must be an integer in [0, 256] (0: no validation curve)")
        return self


GROUPS = {"task": TaskConfig, "loop": LoopConfig, "replay": ReplayConfig,
          "network": NetworkConfig, "guidance": GuidanceConfig, "evaluation": EvalConfig}
# Fixed by their own flags (--algo, --preset, --total-steps, the env's names), not by --set.
TOP = ("algo", "preset", "env_overrides")
# Every flat setting name: its group.
SETTINGS = {f.name: group for group, cls in GROUPS.items() for f in dataclasses.fields(cls)}

# The options retired from the trainer, each refused by name where it is set (--set, an option
# set's JSON): where its figures are, and the commit whose code last ran them. An older
# run folder's config.json that holds one at its off value (RETIRED_OFF) still loads.
_STUDY = "docs/notes/learning-study.md"


def _why(what: str, verdict: str, round_: int, commit: str) -> str:
    return f"{what}: {verdict} ({_STUDY}, round {round_}; last run at commit {commit})"


RETIRED = {
    "q_filter": _why("the Q-filter on the margin loss", "refuted", 4, "11fd2a6"),
    "demo_fade_steps": _why("the fading margin weight", "refuted", 4, "11fd2a6"),
    "jump_start": _why("the jump start", "refuted", 4, "11fd2a6"),
    "jump_horizon": _why("the jump start's horizon", "refuted", 4, "11fd2a6"),
    "jump_step": _why("the jump start's step", "refuted", 4, "11fd2a6"),
    "jump_tolerance": _why("the jump start's tolerance", "refuted", 4, "11fd2a6"),
    "distill_steps": _why("a distillation phase before TD", "refuted", 5, "8579055")
    + "; a whole run without TD is loss=imitation",
    "aim_refine": _why("the learned aim refined by its flown strikes", "refuted", 7, "592db4e"),
    "layer_norm": _why("LayerNorm in the Q-network", "in no option set", 2, "9c83805"),
    "huber_delta": _why("the Huber TD loss", "in no option set", 2, "9c83805"),
    "explore_spread": "Ape-X-style per-table exploration: never studied (added at commit "
                      "558a84c)",
    "her_prob": "hindsight relabelling: built and tested, never studied (docs/skills.md; added "
                "at commit 176700d)",
}
RETIRED_OFF = {"q_filter": (False, 0), "demo_fade_steps": (0, 0.0), "jump_start": (False, 0),
               "distill_steps": (0, 0.0), "aim_refine": (False, 0), "layer_norm": (False, 0),
               "huber_delta": (0, 0.0), "explore_spread": (0, 0.0), "her_prob": (0, 0.0),
               "jump_horizon": (60, 60.0), "jump_step": (5, 5.0), "jump_tolerance": (0.05,)}
# distill_steps at or beyond this many env steps was the old spelling of loss=imitation
NO_TD = 1e9


def read_distill_steps(points: list[dict[str, Any]], total_steps: int
                       ) -> tuple[list[dict[str, Any]], str | None]:
    """Sweep points without the old `distill_steps` (nor a retired hyper-parameter at its off
    value, as an older config.json holds them), and the loss it spelt: "imitation" for a
    distillation phase as long as the run or longer (the old DAgger recipes gave NO_TD), None
    where it is absent or 0. RetiredSetting for a phase that ends inside the run, or a retired
    hyper-parameter that is on."""
    for p in points:
        for name, value in p.items():
            if name in RETIRED and name != "distill_steps" and value not in RETIRED_OFF[name]:
                raise RetiredSetting(retired_message(name))
    values = {float(p.get("distill_steps", 0)) for p in points}
    rest = [{k: v for k, v in p.items() if k not in RETIRED} for p in points]
    if values <= {0.0}:
        return rest, None
    if min(values) >= min(NO_TD, total_steps):
        return rest, "imitation"
    raise RetiredSetting(retired_message("distill_steps"))


class RetiredSetting(ValueError):
    pass


def retired_message(name: str) -> str:
    return (f"{name}: retired from the trainer ({RETIRED[name]}); it is no longer a setting")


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
    env_overrides: tuple[tuple[str, float], ...] = ()
    task: TaskConfig = dataclasses.field(default_factory=TaskConfig)
    loop: LoopConfig = dataclasses.field(default_factory=LoopConfig)
    replay: ReplayConfig = dataclasses.field(default_factory=ReplayConfig)
    network: NetworkConfig = dataclasses.field(default_factory=NetworkConfig)
    guidance: GuidanceConfig = dataclasses.field(default_factory=GuidanceConfig)
    evaluation: EvalConfig = dataclasses.field(default_factory=EvalConfig)

    @classmethod
    def from_settings(cls, settings: dict[str, Any] | None = None, /, *, old: bool = False,
                      **names: Any) -> TrainConfig:
        """A config from flat names (`num_envs=16`, or `"loop.num_envs"` in `settings`), every
        other setting at its default. ValueError naming an unknown name; RetiredSetting naming
        a retired one (`old`: an older config.json, where a retired name at its off value is
        dropped). `imitation` given without `loss` learns both losses, as it always did."""
        return cls().with_settings(settings, old=old, **names)

    def with_settings(self, settings: dict[str, Any] | None = None, /, *, old: bool = False,
                      **names: Any) -> TrainConfig:
        """This config with the flat names given changed (see `from_settings`)."""
        names = {**(settings or {}), **names}
        top, groups = {}, {g: {} for g in GROUPS}
        for name, value in names.items():
            group, _, field = name.rpartition(".")
            if not group and field in TOP:
                top[field] = value
            elif field in SETTINGS and group in ("", SETTINGS[field]):
                groups[SETTINGS[field]][field] = value
            elif field in RETIRED:
                if old and value in RETIRED_OFF.get(field, ()):
                    continue
                raise RetiredSetting(retired_message(field))
            else:
                raise ValueError(f"{name}: unknown setting; the settings are "
                                 f"{sorted(SETTINGS)} (or GROUP.NAME, groups {list(GROUPS)}; "
                                 f"`gdqn-jax settings` lists them)")
        guidance = groups["guidance"]
        if "imitation" in guidance and "loss" not in guidance:
            guidance["loss"] = "td" if _imitation_name(guidance["imitation"]) == "off" \
                else "td+imitation"
        if "env_overrides" in top:
            top["env_overrides"] = tuple(tuple(kv) for kv in top["env_overrides"])
        if "hidden" in groups["network"]:
            groups["network"]["hidden"] = tuple(groups["network"]["hidden"])
        return dataclasses.replace(self, **top, **{
            g: dataclasses.replace(getattr(self, g), **kw) for g, kw in groups.items() if kw})

    def settings(self) -> dict[str, Any]:
        """Every flat name and its value (the inverse of `from_settings`)."""
        out = {name: getattr(self, name) for name in TOP}
        for group in GROUPS:
            out.update(dataclasses.asdict(getattr(self, group)))
        return out

    def to_json(self) -> dict[str, Any]:
        """The nested form written to a run folder's config.json."""
        out = {"algo": self.algo, "preset": self.preset,
               "env_overrides": [list(kv) for kv in self.env_overrides]}
        for group in GROUPS:
            values = dataclasses.asdict(getattr(self, group))
            if "hidden" in values:
                values["hidden"] = list(values["hidden"])
            out[group] = values
        return out

    @classmethod
    def from_json(cls, obj: dict[str, Any]) -> TrainConfig:
        """A config.json's config, nested (this version) or flat (older ones: retired names at
        their off value are dropped; distill_steps is read by the run spec)."""
        flat = {}
        for key, value in obj.items():
            if key in GROUPS and isinstance(value, dict):
                flat.update({f"{key}.{k}": v for k, v in value.items()})
            else:
                flat[key] = value
        return cls.from_settings(flat, old=True)

    def validate(self) -> TrainConfig:
        """Each group's own checks, then those that span groups (ValueError naming one)."""
        def need(cond, where, what):
            if not cond:
                group, _, name = where.partition(".")
                value = getattr(getattr(self, group), name) if name else getattr(self, where)
                raise ValueError(f"TrainConfig.{where} = {value!r}: {what}")

        need(self.algo in ALGOS, "algo", f"choose one of {list(ALGOS)}")
        for group in GROUPS:
            getattr(self, group).validate()
        loop, replay, net, guide = self.loop, self.replay, self.network, self.guidance
        need(replay.buffer_size % loop.num_envs == 0, "replay.buffer_size",
             f"must be a multiple of num_envs ({loop.num_envs}), so each table keeps its slots")
        need(loop.learning_starts >= replay.batch_size, "loop.learning_starts",
             f"must be an integer >= batch_size ({replay.batch_size})")
        reach = (replay.n_step - 1) * loop.num_envs
        need(loop.learning_starts > reach, "loop.learning_starts",
             f"must exceed (n_step - 1) * num_envs = {reach}, so full n-step windows exist")
        need(replay.buffer_size > reach, "replay.buffer_size",
             f"must exceed (n_step - 1) * num_envs = {reach}")
        if self.task.goals:
            need(self.algo != "ddpg", "task.goals", "the goal-conditioned task trains GDQN or DDQN")
            need(net.features in GOAL_FEATURES, "network.features",
                 f"a goal-conditioned run takes one of {list(GOAL_FEATURES)}")
            need(guide.teacher in ("paper", "aimed"), "guidance.teacher",
                 "a goal-conditioned run is guided by 'aimed' (the skill teacher) or 'paper'")
            for name, plain in (("aim_width", AIM_WIDTH), ("aim_fit_pucks", FIT_PUCKS),
                                ("aim_fit_steps", FIT_STEPS)):
                need(getattr(net, name) == plain, f"network.{name}",
                     "shapes the learned aim of the striking env (not a goal run's)")
            need(net.policy != "aim_controller", "network.policy",
                 "flies the striking env's learned aim (not a goal run's)")
        if self.task.history:
            need(net.features in ("raw", "geom", "line") and not self.task.goals
                 and self.algo != "ddpg", "task.history",
                 "takes GDQN or DDQN on the striking env with features 'raw', 'geom' or 'line' "
                 "(the history goes in after them)")
        if self.algo == "ddpg":  # continuous actions: no grid, no teacher, one table
            plain = TrainConfig()
            for where in ("loop.num_envs", "loop.updates_per_step", "loop.average_rate",
                          "replay.n_step",
                          "guidance.teacher", "loop.learning_starts_episodes",
                          "guidance.imitation", "guidance.loss", "network.features",
                          "guidance.aim_goal_bonus", "guidance.aim_search",
                          "guidance.aim_margin", "network.policy"):
                group, name = where.split(".")
                value = getattr(getattr(plain, group), name)
                need(getattr(getattr(self, group), name) == value, where,
                     f"DDPG supports only {value!r}")
        return self

    @property
    def num_chunks(self) -> int:
        return self.loop.total_steps // self.loop.chunk_steps

    @property
    def scan_steps(self) -> int:
        """Scan steps per chunk: each steps every table once."""
        return self.loop.chunk_steps // self.loop.num_envs


def describe() -> list[tuple[str, str, str, str]]:
    """(name, group, default, meaning) of every static setting, group by group."""
    rows = []
    for group, cls in GROUPS.items():
        plain = cls()
        for f in dataclasses.fields(cls):
            rows.append((f.name, group, repr(getattr(plain, f.name)), f.metadata["meaning"]))
    return rows
