"""Named option sets: a whole training setup (hyper-parameters, static settings, env values)
under one name, for `gdqn-jax train --hparams NAME` (or `--hparams FILE.json` of the same shape).
`--set` flags apply on top of a set.

The shipped sets are the JSON files of `gdqn_jax/configs/` (`paper`, `authors`, `striker`,
`standalone`, `beyond`, `skills`), each
with a line on what it is under "about":

    {"about": "...", "hparams": {name: value}, "config": {name: value}, "env": {name: value}}

A set's names are checked when it is read: an unknown section or name is refused, naming it.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from gdqn_jax.agents.config import RETIRED, SETTINGS, retired_message
from gdqn_jax.agents.registry import algo_module
from gdqn_jax.env.params import FIELD_NAMES

CONFIGS = Path(__file__).resolve().parent.parent / "configs"
KEYS = ("hparams", "config", "env")
# Fixed by their own flags (--algo, --preset, --total-steps), not by a set.
NOT_IN_SETS = {"algo", "preset", "total_steps", "env_overrides"}


# The sets' old names, still read, each with a note naming the new one.
RENAMED = {"standalone": "dagger", "striker": "advice", "beyond": "narrow_aim"}


def renamed(name: str) -> tuple[str, str | None]:
    """(the set's current name, a note where `name` is an old one)."""
    if name in RENAMED:
        new = RENAMED[name]
        return new, f"note: option set {name!r} is now called {new!r}"
    return name, None


def shipped() -> list[str]:
    """The names of the shipped option sets."""
    return sorted(p.stem for p in CONFIGS.glob("*.json"))


def _names(section: str, algo: str) -> set[str]:
    if section == "hparams":
        return set(algo_module(algo).HPARAM_NAMES)
    if section == "config":
        return set(SETTINGS) - NOT_IN_SETS
    return set(FIELD_NAMES)


def check(data: Any, where: str, algo: str = "gdqn") -> dict[str, dict[str, Any]]:
    """The set's three sections, or ValueError naming the first unknown section or name."""
    if not isinstance(data, dict):
        raise ValueError(f"{where}: an option set is a JSON object with the sections "
                         f"{list(KEYS)} (and an optional \"about\")")
    for key in data:
        if key not in (*KEYS, "about"):
            raise ValueError(f"{where}: unknown key {key!r}; an option set has the sections "
                             f"{list(KEYS)} and an optional \"about\"")
    out = {}
    for section in KEYS:
        values = data.get(section, {})
        if not isinstance(values, dict):
            raise ValueError(f"{where}: section {section!r} must be an object of name: value")
        valid = _names(section, algo)
        for name in values:
            if (section, name) == ("hparams", "distill_steps"):
                continue  # the old spelling of loss=imitation, read by the caller
            if name in RETIRED and name not in valid:
                raise ValueError(f"{where}: section {section!r}: {retired_message(name)}")
            if name not in valid:
                raise ValueError(f"{where}: unknown key {name!r} in section {section!r}; "
                                 f"valid: {sorted(valid)}")
        out[section] = dict(values)
    return out


def option_set(name: str, algo: str = "gdqn") -> dict[str, dict[str, Any]]:
    """The shipped set `name`, or one read from a JSON file. ValueError naming the set on an
    unknown name, an unreadable file, or an unknown section or name in it."""
    where = f"--hparams {name!r}"
    name = renamed(name)[0]
    if name in shipped():
        path = CONFIGS / f"{name}.json"
    elif name.endswith(".json"):
        path = Path(name)
    else:
        raise ValueError(f"{where}: unknown option set; choose one of {shipped()} or give a "
                         f"FILE.json")
    try:
        data = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise ValueError(f"{where}: cannot read the option set ({err})") from None
    return check(data, where, algo)
