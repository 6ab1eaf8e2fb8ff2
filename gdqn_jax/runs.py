"""Run folders: config.json, metrics.csv, timings.csv and checkpoints (host side only).

Checkpoints are msgpack (flax.serialization), never pickle, so a checkpoint from elsewhere cannot
run code. Every file is written to a temporary name in the same folder and renamed into place,
so a run killed at any moment leaves either the old file or the new one, never half of one; a
checkpoint also carries a SHA-256 of its payload, so a damaged file is refused, not read.

Every checkpoint records the format of its train state (`CHECKPOINT_FORMAT`). One of an older
format is migrated when it is read (with a `CheckpointMigrated` warning) where a migration is
cheap, and `gdqn-jax migrate DIR` rewrites the file in the current format; one of a newer or
unknown format is refused, naming both formats.
"""

from __future__ import annotations

import csv
import dataclasses
import hashlib
import io
import json
import warnings
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import msgpack
import numpy as np
from flax import serialization

from gdqn_jax.agents.config import TrainConfig, read_distill_steps
from gdqn_jax.files import atomic_write_bytes, atomic_write_text  # noqa: F401  (re-exported)

CHECKPOINT = "checkpoint.msgpack"
MAGIC = b"GDQNJAX1"

# The format of a checkpoint's train state. A checkpoint records it in its "format" field; one
# without the field is of format 1 or 2, told apart by its replay buffer. Whoever changes the
# structure of a train state bumps this number and, where it is cheap, adds a migration from the
# previous format to MIGRATIONS (below), so that older run folders still resume.
#   1  the replay buffer held one array per transition field (buffer.data.obs, ...); no field
#   2  the buffer packs each transition into one uint32 row (buffer.rows); no field
#   3  the "format" field; GDQN's train state holds the guide's plan (None unless teacher=oracle)
#   4  GDQN's train state holds each table's aim, searched once per episode (None unless the aim
#      or advice features or the aimed teacher use it). A format-3 run that used it cannot be
#      migrated without its env (the aim would have to be searched again): it is refused.
#   5  GDQN's train state nests the learner (networks, optimiser, target schedule, updates) and
#      the tables (env state, obs, OU noise, guided flag, return, plan, aim) as named pytrees,
#      and holds the jump start's curriculum (None unless jump_start)
#   6  the env states of the task family's runs hold their episode's world (env.state.World:
#      gain, restitution, delay, noise, command queue); a stationary run's hold none, so a
#      format-5 state is read as it is
#   7  GDQN's train state no longer holds the jump start's curriculum (the option was retired):
#      a format-6 state's empty field is dropped; a jump-start run's is refused by name
#   8  a world holds the mallet's previous velocity (World.prev_vel, the history env's input):
#      a format-7 world gets zeros, as at a reset
#   9  a GDQN learner may keep a Polyak average of its weights (Learner.average,
#      LoopConfig.average_rate): a format-8 learner gets None, as a run without one
CHECKPOINT_FORMAT = 9


class RunFolderError(ValueError):
    """The folder is not a run folder, or its files are damaged."""


class CheckpointMigrated(UserWarning):
    """A checkpoint of an older format was migrated in memory as it was read."""


def _is_key(x) -> bool:
    return isinstance(x, jax.Array) and jnp.issubdtype(x.dtype, jax.dtypes.prng_key)


def _to_host(tree):
    """Typed PRNG keys become their raw uint32 data; everything else numpy."""
    return jax.tree.map(lambda x: np.asarray(jax.random.key_data(x) if _is_key(x) else x), tree)


def save_checkpoint(folder: Path | str, state: Any, meta: dict) -> None:
    """Write `state` (any pytree, keys included) and a JSON-able `meta` atomically."""
    payload = serialization.to_bytes(_to_host(state))
    _write_record(Path(folder) / CHECKPOINT, payload, json.dumps(meta, sort_keys=True))


def _write_record(path: Path, payload: bytes, meta_json: str) -> None:
    record = msgpack.packb(
        {"format": CHECKPOINT_FORMAT, "meta": meta_json,
         "sha256": hashlib.sha256(payload).hexdigest(), "state": payload},
        use_bin_type=True,
    )
    atomic_write_bytes(path, MAGIC + record)


# ----------------------------------------------------------------------------------------------
# formats and migrations (on the raw state dict, so they need no template)

_TRANSITION_FIELDS = ("obs", "action", "reward", "next_obs", "terminated")


def _map_dicts(tree: Any, fn) -> Any:
    """fn applied to every dict of a nested state dict, innermost first."""
    if isinstance(tree, dict):
        return fn({k: _map_dicts(v, fn) for k, v in tree.items()})
    return tree


def _is_field_buffer(d: dict) -> bool:
    data = d.get("data")
    return isinstance(data, dict) and set(_TRANSITION_FIELDS) <= set(data) and "size" in d


def pack_rows(data: dict) -> np.ndarray:
    """Format 1 -> 2 for one buffer: the per-field arrays (leading axes [..., capacity]) as one
    uint32 row per transition, the fields in Transition order, 32-bit values bit for bit and
    bools as 0 / 1 (the layout of agents/replay.py since format 2)."""
    lead = np.shape(data["reward"])
    words = []
    for name in _TRANSITION_FIELDS:
        x = np.ascontiguousarray(data[name])
        if x.dtype == np.bool_:
            x = x.astype(np.uint32)
        elif x.dtype.itemsize == 4:
            x = x.view(np.uint32)
        else:
            raise RunFolderError(f"buffer field {name!r} of dtype {x.dtype}: not a 32-bit leaf")
        words.append(x.reshape(lead + (-1,)))
    return np.concatenate(words, axis=-1)


def _format_1_to_2(state: dict, folder=None) -> dict:
    def fix(d):
        if not _is_field_buffer(d):
            return d
        rest = {k: v for k, v in d.items() if k != "data"}
        return {"rows": pack_rows(d["data"]), **rest}

    return _map_dicts(state, fix)


def _format_2_to_3(state: dict, folder=None) -> dict:
    # Before format 3 every GDQN run was guided by the paper's teacher, which has no plan.
    if isinstance(state, dict) and "guided" in state and "plan" not in state:
        return {**state, "plan": None}
    return state


def _format_3_to_4(state: dict, folder=None) -> dict:
    # A run with no aim (the paper's features and teacher) holds None there.
    if isinstance(state, dict) and "guided" in state and "aim" not in state:
        return {**state, "aim": None}
    return state


LEARNER_FIELDS = ("params", "target_params", "opt_state", "target", "updates")
TABLE_FIELDS = ("env_state", "obs", "ou", "guided", "episode_return", "plan", "aim")


def _format_4_to_5(state: dict, folder=None) -> dict:
    # The same leaves, regrouped: a GDQN state is told by its guided flag (DDPG's has none).
    if not (isinstance(state, dict) and "guided" in state and "learner" not in state):
        return state
    rest = {k: v for k, v in state.items() if k not in LEARNER_FIELDS + TABLE_FIELDS}
    return {"learner": {k: state[k] for k in LEARNER_FIELDS},
            "tables": {k: state[k] for k in TABLE_FIELDS}, **rest, "jump": None}


_ENV_STATE_FIELDS = {"mallet_pos", "mallet_vel", "puck_pos", "puck_vel", "time"}


def _format_5_to_6(state: dict, folder=None) -> dict:
    # A format-5 run is of today's stationary task: each env state holds no world (None).
    return _map_dicts(state, lambda d: {**d, "world": None} if set(d) == _ENV_STATE_FIELDS
                      else d)


def _format_6_to_7(state: dict, folder=None) -> dict:
    if not (isinstance(state, dict) and "learner" in state and "jump" in state):
        return state
    if state["jump"] not in (None, {}):
        raise RunFolderError(f"{folder}: a jump_start run; the jump start was retired (its "
                             "figures: docs/notes/learning-study.md, round 4), so it cannot "
                             "resume")
    return {k: v for k, v in state.items() if k != "jump"}


_WORLD_FIELDS = {"gain", "restitution", "delay", "pos_noise", "vel_noise", "seed", "queue"}


def _format_7_to_8(state: dict, folder=None) -> dict:
    # A world's previous mallet velocity, zeros (its leading axes: the queue's, less [D, 2]).
    def world(d):
        if set(d) != _WORLD_FIELDS:
            return d
        queue = np.asarray(d["queue"])
        return {**d, "prev_vel": np.zeros(queue.shape[:-2] + (2,), np.float32)}

    return _map_dicts(state, world)


def _format_8_to_9(state: dict, folder=None) -> dict:
    # A GDQN learner kept no Polyak average of its weights before format 9.
    if isinstance(state, dict) and isinstance(state.get("learner"), dict):
        return {**state, "learner": {**state["learner"], "average": None}}
    return state


# Each takes the raw state dict and the run folder it was read from (None if unknown).
MIGRATIONS = {1: _format_1_to_2, 2: _format_2_to_3, 3: _format_3_to_4,
              4: _format_4_to_5, 5: _format_5_to_6, 6: _format_6_to_7,
              7: _format_7_to_8, 8: _format_8_to_9}  # format n -> n + 1


def state_format(record: dict, state: Any) -> int:
    """The format of a checkpoint from its record and raw state dict; ValueError if unknown."""
    if "format" in record:
        value = record["format"]
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"unknown checkpoint format {value!r}")
        return value
    found = []
    _map_dicts(state, lambda d: found.append(_is_field_buffer(d)) or d)
    return 1 if any(found) else 2


def format_refusal(path: Path, version: int) -> str | None:
    """Why a checkpoint of `version` cannot be read here (None: it can, maybe by migration)."""
    if version > CHECKPOINT_FORMAT:
        return (f"{path}: checkpoint format {version}, but this gdqn_jax reads format "
                f"{CHECKPOINT_FORMAT} (and migrates older ones): it was written by a newer "
                f"gdqn_jax; read it with that version or a later one")
    missing = [v for v in range(version, CHECKPOINT_FORMAT) if v not in MIGRATIONS]
    if missing:
        return (f"{path}: checkpoint format {version}, but this gdqn_jax reads format "
                f"{CHECKPOINT_FORMAT} and has no migration from format {missing[0]}: resume it "
                f"with the gdqn_jax that wrote it, or train into a new folder")
    return None


def migrate_state(state: Any, version: int, folder: Path | str | None = None) -> Any:
    """A raw state dict of format `version` brought to CHECKPOINT_FORMAT (`folder`: the run folder
    it was read from, whose config some migrations read)."""
    for v in range(version, CHECKPOINT_FORMAT):
        state = MIGRATIONS[v](state, folder)
    return state


def _read_record(folder: Path | str) -> tuple[Path, dict, bytes]:
    """(path, record, payload) of a folder's checkpoint, checked for magic and checksum."""
    path = Path(folder) / CHECKPOINT
    if not path.is_file():
        raise RunFolderError(f"{folder}: no {CHECKPOINT}; is this a run folder?")
    blob = path.read_bytes()
    if not blob.startswith(MAGIC):
        raise RunFolderError(f"{path}: not a gdqn_jax checkpoint")
    try:
        record = msgpack.unpackb(blob[len(MAGIC):], raw=False)
        payload = record["state"]
        json.loads(record["meta"])
    except Exception as err:  # any decoding failure means a damaged file
        raise RunFolderError(f"{path}: damaged checkpoint ({err})") from None
    if hashlib.sha256(payload).hexdigest() != record.get("sha256"):
        raise RunFolderError(f"{path}: checksum mismatch, the checkpoint is damaged")
    return path, record, payload


def _raw_state(path: Path, record: dict, payload: bytes) -> tuple[Any, int]:
    try:
        state = serialization.msgpack_restore(payload)
    except Exception as err:
        raise RunFolderError(f"{path}: damaged checkpoint ({err})") from None
    try:
        version = state_format(record, state)
    except ValueError as err:
        raise RunFolderError(f"{path}: {err}; this gdqn_jax reads format {CHECKPOINT_FORMAT}") \
            from None
    return state, version


def checkpoint_format(folder: Path | str) -> int:
    """The format of a run folder's checkpoint (RunFolderError if there is none, or damaged)."""
    path, record, payload = _read_record(folder)
    return _raw_state(path, record, payload)[1]


def migrate_checkpoint(folder: Path | str) -> tuple[int, int]:
    """Rewrite a folder's checkpoint in the current format; the old file is kept beside it as
    checkpoint.format<N>.msgpack. Returns (old format, new format); (n, n) when it was current."""
    path, record, payload = _read_record(folder)
    state, version = _raw_state(path, record, payload)
    if version == CHECKPOINT_FORMAT:
        return version, version
    why = format_refusal(path, version)
    if why:
        raise RunFolderError(why)
    new_payload = serialization.msgpack_serialize(migrate_state(state, version, folder))
    backup = path.with_name(f"checkpoint.format{version}.msgpack")
    atomic_write_bytes(backup, path.read_bytes())
    _write_record(path, new_payload, record["meta"])
    return version, CHECKPOINT_FORMAT


def _check_shapes(path: Path, template: Any, restored: Any) -> None:
    """flax restores leaves by name only; a leaf of another shape (a resized buffer, another number
    of seeds) would otherwise slip through and fail, or worse run, much later."""
    flat_t, _ = jax.tree_util.tree_flatten_with_path(template)
    flat_r = jax.tree.leaves(restored)
    if len(flat_t) != len(flat_r):  # e.g. a leaf the older format had no value for
        names = lambda tree: [jax.tree_util.keystr(w)
                              for w, _ in jax.tree_util.tree_flatten_with_path(tree)[0]]
        have = set(names(restored))
        missing = [k for k in names(template) if k not in have]
        raise RunFolderError(
            f"{path}: the checkpoint's train state has {len(flat_r)} leaves but this run's has "
            f"{len(flat_t)} (missing: {', '.join(missing[:3]) or 'none by name'}); it was "
            f"written by another version of gdqn_jax or for another config, so it cannot be "
            f"resumed: train into a new folder, or resume it with the version that wrote it")
    for (where, t), r in zip(flat_t, flat_r, strict=True):
        if np.shape(t) != np.shape(r):
            raise RunFolderError(
                f"{path}: leaf {jax.tree_util.keystr(where)} has shape {np.shape(r)} in the "
                f"checkpoint but {np.shape(t)} in this run's train state; the checkpoint belongs "
                f"to another config or version of gdqn_jax: train into a new folder")


def _current_state(folder: Path | str, migrate: bool, stacklevel: int = 3) -> tuple[Any, dict]:
    """(raw state dict in the current format, meta) of a folder's checkpoint."""
    path, record, payload = _read_record(folder)
    meta = json.loads(record["meta"])
    state, version = _raw_state(path, record, payload)
    if version != CHECKPOINT_FORMAT:
        why = format_refusal(path, version)
        if why:
            raise RunFolderError(why)
        if not migrate:
            raise RunFolderError(
                f"{path}: checkpoint format {version}, but this gdqn_jax reads format "
                f"{CHECKPOINT_FORMAT}: run `gdqn-jax migrate {folder}` to rewrite it")
        state = migrate_state(state, version, folder)
        warnings.warn(
            f"{path}: checkpoint format {version} migrated in memory to format "
            f"{CHECKPOINT_FORMAT}; `gdqn-jax migrate {folder}` rewrites the file",
            CheckpointMigrated, stacklevel=stacklevel)
    return state, meta


def read_state(folder: Path | str, *, migrate: bool = True) -> tuple[Any, dict]:
    """(state, meta) of a folder's checkpoint without a template: the train state as nested dicts
    of numpy arrays, in the current format (migrated as `load_checkpoint` does), PRNG keys as
    their raw uint32 data. For reading a part of it, such as the networks."""
    return _current_state(folder, migrate)


def load_checkpoint(folder: Path | str, template: Any, *, migrate: bool = True
                    ) -> tuple[Any, dict]:
    """Read a checkpoint into the structure of `template` (which fixes shapes and key leaves).

    A checkpoint of an older format is migrated in memory, with a `CheckpointMigrated` warning
    (with migrate=False it is refused instead); the file itself is left as it is."""
    state, meta = _current_state(folder, migrate)
    path = Path(folder) / CHECKPOINT
    host_template = _to_host(template)
    try:
        restored = serialization.from_state_dict(host_template, state)
    except (ValueError, KeyError, TypeError) as err:
        raise RunFolderError(
            f"{path}: the checkpoint's train state does not match this version of gdqn_jax or this "
            f"run's config ({err}); it was written by another version or config, so it cannot be "
            f"resumed: train into a new folder") from None
    _check_shapes(path, host_template, restored)

    def back(t, r):
        if _is_key(t):
            return jax.random.wrap_key_data(jnp.asarray(r), impl=jax.random.key_impl(t))
        return jnp.asarray(r, dtype=t.dtype)

    return jax.tree.map(back, template, restored), meta


def write_json(path: Path | str, obj: Any) -> None:
    atomic_write_text(path, json.dumps(obj, indent=2, sort_keys=True) + "\n")


def read_json(path: Path | str) -> Any:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as err:
        raise RunFolderError(f"{path}: cannot read ({err})") from None


def format_value(v: Any) -> str:
    """One canonical text form per number, so identical runs give identical bytes."""
    if isinstance(v, (bool, np.bool_)):
        return str(int(v))
    if isinstance(v, (int, np.integer)):
        return str(int(v))
    if isinstance(v, (float, np.floating)):
        return repr(float(np.float32(v)))
    return str(v)


def write_csv(path: Path | str, rows: list[dict], columns: list[str]) -> None:
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(columns)
    for row in rows:
        writer.writerow([format_value(row.get(c, "")) for c in columns])
    atomic_write_text(path, buf.getvalue())


def read_csv(path: Path | str) -> list[dict[str, str]]:
    path = Path(path)
    if not path.is_file():
        return []
    with path.open(newline="") as f:
        return list(csv.DictReader(f))


@dataclasses.dataclass
class RunSpec:
    """What a run folder is: enough to rebuild the program and resume it exactly."""

    config: TrainConfig
    points: list[dict[str, float]]  # one dict of hyper-parameters per sweep point
    seeds: list[int]
    # A multi-process sweep: this process owns every part_count-th element from part_index.
    part_index: int = 0
    part_count: int = 1
    # The oracle's best returns on the fixed layouts ({name: return}); metrics.csv then gains
    # optimality = policy's return / oracle's, per layout and averaged. None: see default_oracle.
    oracle: dict[str, float] | None = None
    option_set: str | None = None  # the --hparams set the run was built from (a record only)
    # The oracle on the first `count` random evaluation layouts: {"count", "best_return" (their
    # mean), "goal_rate"}; metrics.csv then gains optimality_random. None: see default_oracle.
    oracle_random: dict[str, float] | None = None
    # The validation oracle on the run's validation layouts ({"count", "best_return",
    # "goal_rate"}); metrics.csv then gains optimality_validation. See default_oracle_validation.
    oracle_validation: dict[str, float] | None = None

    @property
    def full_batch(self) -> list[tuple[int, int]]:
        """(point index, seed) of every element of the sweep, points outermost."""
        return [(p, s) for p in range(len(self.points)) for s in self.seeds]

    @property
    def batch(self) -> list[tuple[int, int]]:
        """The elements this process trains."""
        return self.full_batch[self.part_index::self.part_count]

    def to_json(self) -> dict:
        return {"config": self.config.to_json(), "points": self.points, "seeds": self.seeds,
                "part_index": self.part_index, "part_count": self.part_count,
                "oracle": self.oracle, "option_set": self.option_set,
                "oracle_random": self.oracle_random,
                **({"oracle_validation": self.oracle_validation}
                   if self.oracle_validation else {})}

    @staticmethod
    def from_json(obj: dict) -> RunSpec:
        try:
            config = TrainConfig.from_json(obj["config"])
            points, loss = read_distill_steps(list(obj["points"]), config.loop.total_steps)
            config = config.with_settings(loss=loss) if loss else config
            return RunSpec(config, points, list(obj["seeds"]),
                           int(obj.get("part_index", 0)), int(obj.get("part_count", 1)),
                           obj.get("oracle"), obj.get("option_set"),
                           obj.get("oracle_random"), obj.get("oracle_validation"))
        except (KeyError, TypeError, ValueError) as err:
            raise RunFolderError(f"config.json is not a gdqn_jax run spec ({err})") from None
