"""A trained policy as one small file to share: `gdqn-jax export RUN_DIR --out FILE`.

A checkpoint holds the whole train state, the replay buffer included (most of its bytes); the
policy file holds one element's network parameters and the run's config.json, which is all
`gdqn_jax.load_policy` and `gdqn-jax play` need, and they take the file in place of a run folder:

    gdqn-jax export runs/train --seed 0 --out striker.policy
    policy = gdqn_jax.load_policy("striker.policy")

The file is msgpack (never pickle, so loading it cannot run code) behind a magic string, with a
SHA-256 of its parameters, written to a temporary name and renamed into place.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path
from typing import Any

import jax
import msgpack
import numpy as np
from flax import serialization

from gdqn_jax import runs

MAGIC = b"GDQNPOL1"
POLICY_FORMAT = 1


def default_path(run_dir: Path | str, point: int, seed: int) -> Path:
    """Where `export` writes without --out: beside the run's files."""
    return Path(run_dir) / f"policy-point{point}-seed{seed}.msgpack"


def policy_bytes(run_config: dict, point: int, seed: int, env_steps: int, params: Any) -> bytes:
    """The file's bytes: the run's config.json, the element chosen and its networks' parameters
    (a flax state dict, as numpy arrays)."""
    payload = serialization.msgpack_serialize(
        serialization.to_state_dict(_host(params)))
    record = {"format": POLICY_FORMAT, "run_config": json.dumps(run_config, sort_keys=True),
              "point": int(point), "seed": int(seed), "env_steps": int(env_steps),
              "sha256": hashlib.sha256(payload).hexdigest(), "params": payload}
    return MAGIC + msgpack.packb(record, use_bin_type=True)


def _host(tree: Any) -> Any:
    return jax.tree.map(np.asarray, tree)


def read_policy_file(path: Path | str) -> dict[str, Any]:
    """The record of a policy file: run_config (config.json's dict), point, seed, env_steps and
    params (the networks as a state dict of numpy arrays). RunFolderError for a file that is not
    one, or is damaged."""
    path = Path(path)
    blob = path.read_bytes()
    if not blob.startswith(MAGIC):
        hint = (" (a checkpoint: give its run folder)" if blob.startswith(runs.MAGIC) else "")
        raise runs.RunFolderError(f"{path}: not a gdqn_jax policy file{hint}; "
                                  f"`gdqn-jax export RUN_DIR` writes one")
    try:
        record = msgpack.unpackb(blob[len(MAGIC):], raw=False)
        payload = record["params"]
        version = int(record["format"])
        out = {"run_config": json.loads(record["run_config"]), "point": int(record["point"]),
               "seed": int(record["seed"]), "env_steps": int(record["env_steps"])}
    except Exception as err:  # any decoding failure means a damaged file
        raise runs.RunFolderError(f"{path}: damaged policy file ({err})") from None
    if version != POLICY_FORMAT:
        raise runs.RunFolderError(f"{path}: policy file format {version}; this gdqn_jax reads "
                                  f"format {POLICY_FORMAT}")
    if hashlib.sha256(payload).hexdigest() != record.get("sha256"):
        raise runs.RunFolderError(f"{path}: checksum mismatch, the policy file is damaged")
    try:
        out["params"] = serialization.msgpack_restore(payload)
    except Exception as err:
        raise runs.RunFolderError(f"{path}: damaged policy file ({err})") from None
    return out
