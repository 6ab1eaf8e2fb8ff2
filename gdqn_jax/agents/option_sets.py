"""Named option sets: a whole training setup (hyper-parameters, static settings, env values)
under one name, for `gdqn-jax train --hparams NAME` (or `--hparams FILE.json` of the same shape).
`--set` flags apply on top of a set.

- "paper": Algorithm 1 as the paper states it, with this project's defaults where it leaves a
  choice: discount 0.99 (the paper's equations carry none, i.e. gamma = 1; the authors' code
  used 0.999), target period in updates, C_0 = 200, C_r = 1.2, mean-reverting OU noise.
- "authors": the authors' published training code where it differs:
  discount 0.999, learning rate 2.5e-5, target period in episodes (first copy after 10,
  C <- 1.2 C every 2 copies), a 300-step episode cap, 5 observation episodes before learning,
  and their mean-repelling OU update with sigma 50 driven by N(0, 0.3^2), i.e. sigma 15 here.
  Its purpose is to say whether the paper's result depends on these settings.
- "striker": the learning study's recipe (docs/learning-study.md): the
  aimed teacher guides, aiming for goals (`aim_goal_bonus=100`), the margin loss (weight 10)
  pulls towards its action on every step (`imitation=2`), the Q-network (256-256) sees the aim
  features and the teacher's advised action (`features=advice`), 16 tables with 5-step targets
  and 4 updates per scan step. Not the paper's algorithm: a guided DQN with far more prior
  knowledge, whose policy consults the teacher at run time. Give it a million env steps or
  more (`--total-steps 1600000`, as `make train` does).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

OPTION_SETS: dict[str, dict[str, dict[str, Any]]] = {
    "paper": {"hparams": {}, "config": {}, "env": {}},
    "authors": {
        "hparams": dict(
            discount=0.999, learning_rate=2.5e-5, target_first=10, target_growth=1.2,
            target_grow_every=2, ou_theta=0.5, ou_sigma=15.0, ou_dt=0.05, ou_repel=1.0,
        ),
        "config": dict(target_unit="episodes", learning_starts_episodes=5),
        "env": dict(max_steps_in_episode=300),
    },
    "striker": {
        "hparams": dict(demo_weight=10.0),
        "config": dict(teacher="aimed", imitation=2, features="advice", num_envs=16, n_step=5,
                       updates_per_step=4, hidden=(256, 256), aim_goal_bonus=100.0),
        "env": {},
    },
}
KEYS = ("hparams", "config", "env")


def option_set(name: str) -> dict[str, dict[str, Any]]:
    """The named set, or one read from a JSON file {"hparams": {}, "config": {}, "env": {}}.
    ValueError naming the set on an unknown name, an unreadable file or an unknown section."""
    if name in OPTION_SETS:
        return {k: dict(v) for k, v in OPTION_SETS[name].items()}
    path = Path(name)
    if not name.endswith(".json"):
        raise ValueError(f"--hparams {name!r}: unknown option set; choose one of "
                         f"{sorted(OPTION_SETS)} or give a FILE.json")
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"--hparams {name!r}: cannot read the option set ({err})") from None
    if not isinstance(data, dict) or set(data) - set(KEYS) or not all(
            isinstance(data.get(k, {}), dict) for k in KEYS):
        raise ValueError(f"--hparams {name!r}: an option set is a JSON object with the "
                         f"sections {list(KEYS)}, each an object of name: value")
    return {k: dict(data.get(k, {})) for k in KEYS}
