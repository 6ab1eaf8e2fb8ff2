"""Run folders: config.json, metrics.csv, timings.csv and checkpoints (host side only).

Checkpoints are msgpack (flax.serialization), never pickle, so a checkpoint from elsewhere cannot
run code. Every file is written to a temporary name in the same folder and renamed into place,
so a run killed at any moment leaves either the old file or the new one, never half of one; a
checkpoint also carries a SHA-256 of its payload, so a damaged file is refused, not read.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import msgpack
import numpy as np
from flax import serialization

CHECKPOINT = "checkpoint.msgpack"
MAGIC = b"GDQNJAX1"


class RunFolderError(ValueError):
    """The folder is not a run folder, or its files are damaged."""


def atomic_write_bytes(path: Path | str, data: bytes) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes it private; results are for sharing
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def atomic_write_text(path: Path | str, text: str) -> None:
    atomic_write_bytes(path, text.encode())


def _is_key(x) -> bool:
    return isinstance(x, jax.Array) and jnp.issubdtype(x.dtype, jax.dtypes.prng_key)


def _to_host(tree):
    """Typed PRNG keys become their raw uint32 data; everything else numpy."""
    return jax.tree.map(lambda x: np.asarray(jax.random.key_data(x) if _is_key(x) else x), tree)


def save_checkpoint(folder: Path | str, state: Any, meta: dict) -> None:
    """Write `state` (any pytree, keys included) and a JSON-able `meta` atomically."""
    payload = serialization.to_bytes(_to_host(state))
    record = msgpack.packb(
        {"meta": json.dumps(meta, sort_keys=True), "sha256": hashlib.sha256(payload).hexdigest(),
         "state": payload},
        use_bin_type=True,
    )
    atomic_write_bytes(Path(folder) / CHECKPOINT, MAGIC + record)


def _check_shapes(path: Path, template: Any, restored: Any) -> None:
    """flax restores leaves by name only; a leaf of another shape (a resized buffer, another number
    of seeds) would otherwise slip through and fail, or worse run, much later."""
    flat_t, _ = jax.tree_util.tree_flatten_with_path(template)
    flat_r = jax.tree.leaves(restored)
    for (where, t), r in zip(flat_t, flat_r, strict=True):
        if np.shape(t) != np.shape(r):
            raise RunFolderError(
                f"{path}: leaf {jax.tree_util.keystr(where)} has shape {np.shape(r)} in the "
                f"checkpoint but {np.shape(t)} in this run's train state; the checkpoint belongs "
                f"to another config or version of gdqn_jax: train into a new folder")


def load_checkpoint(folder: Path | str, template: Any) -> tuple[Any, dict]:
    """Read a checkpoint into the structure of `template` (which fixes shapes and key leaves)."""
    path = Path(folder) / CHECKPOINT
    if not path.is_file():
        raise RunFolderError(f"{folder}: no {CHECKPOINT}; is this a run folder?")
    blob = path.read_bytes()
    if not blob.startswith(MAGIC):
        raise RunFolderError(f"{path}: not a gdqn_jax checkpoint")
    try:
        record = msgpack.unpackb(blob[len(MAGIC):], raw=False)
        payload = record["state"]
        meta = json.loads(record["meta"])
    except Exception as err:  # any decoding failure means a damaged file
        raise RunFolderError(f"{path}: damaged checkpoint ({err})") from None
    if hashlib.sha256(payload).hexdigest() != record.get("sha256"):
        raise RunFolderError(f"{path}: checksum mismatch, the checkpoint is damaged")
    host_template = _to_host(template)
    try:
        restored = serialization.from_bytes(host_template, payload)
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
