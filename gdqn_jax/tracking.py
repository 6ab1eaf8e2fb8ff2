"""Run logs for TensorBoard and Weights & Biases: `--log tensorboard`, `--log wandb`.

Each (point, seed) of a run becomes a run of its own in the tracker, holding the metrics.csv
columns against env steps and the run's configuration (config.json's settings, env overrides and
resolved hyper-parameters, the seed and the point) as hyper-parameters:

    RUN_DIR/tensorboard/point{P}-seed{S}/events.out.tfevents.*   tensorboard --logdir RUN_DIR
    RUN_DIR/wandb/...                                            one W&B run per (point, seed),
                                                                 grouped by the run folder

metrics.csv stays the record: a logger is handed each evaluation's rows once they are in
metrics.csv and the checkpoint, and logs the numbers metrics.csv holds (each read back from its
canonical text). The loggers run on the host between chunks, so the compiled program and the run
folder's own files are those of a run without them. W&B runs offline (under RUN_DIR/wandb, for
`wandb sync`) unless WANDB_MODE says otherwise or the user has logged in (an API key in the
environment or in the netrc file `wandb login` writes).

The backends come from the optional `log` extra; naming an unknown or an uninstalled one is a
ValueError raised before anything is written.
"""

from __future__ import annotations

import importlib
import netrc
import os
import time
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any
from urllib.parse import urlparse

from gdqn_jax import runs
from gdqn_jax.runner import METRIC_COLUMNS, VALIDATION_COLUMNS, RunSpec

INSTALL = "pip install -e '.[log]'"
# backend -> (the module it imports, the package that provides it)
BACKENDS = {
    "tensorboard": ("tensorboard.summary.writer.event_file_writer", "tensorboard"),
    "wandb": ("wandb", "wandb"),
}
NOT_LOGGED = ("point", "seed", "env_steps")  # the run's name and its step, not series
WANDB_PROJECT = "gdqn-jax"
WANDB_HOST = "https://api.wandb.ai"


def parse_backends(values: list[str] | None) -> tuple[str, ...]:
    """The --log values (repeated, or comma lists) as backend names in order, once each.
    ValueError naming an unknown backend, or one whose package is missing and what to install."""
    names: list[str] = []
    for value in values or []:
        for name in (v.strip() for v in value.split(",")):
            if name not in BACKENDS:
                raise ValueError(f"--log {value!r}: unknown backend {name!r}; choose from "
                                 f"{', '.join(BACKENDS)}")
            if name not in names:
                names.append(name)
    for name in names:
        module, package = BACKENDS[name]
        try:
            importlib.import_module(module)
        except ImportError:
            raise ValueError(f"--log {name}: the package {package!r} is not installed; install "
                             f"the log extra: {INSTALL} (or pip install {package})") from None
    return tuple(names)


def element_name(point: int, seed: int) -> str:
    return f"point{point}-seed{seed}"


def hyperparameters(run_config: dict, point: int, seed: int) -> dict[str, Any]:
    """One element's configuration from a run folder's config.json, flat, under the names --set
    takes (settings, env overrides and resolved hyper-parameters share one namespace), with
    `seed`, `point` and `option_set`. Values are numbers, strings or bools, as TensorBoard's
    hyper-parameters are: a list becomes its comma text, None the text "none"."""
    cfg = {}
    for key, value in run_config["config"].items():  # the settings' groups, flattened
        cfg.update(value if isinstance(value, dict) else {key: value})
    env = dict(cfg.pop("env_overrides", []))
    resolved = run_config.get("hparams_resolved") or []
    hp = resolved[point] if point < len(resolved) else run_config["points"][point]
    flat = {**cfg, **env, **hp, "point": point, "seed": seed,
            "option_set": run_config.get("option_set")}
    return {k: _scalar(v) for k, v in sorted(flat.items())}


def _scalar(v: Any) -> Any:
    if v is None:
        return "none"
    if isinstance(v, (list, tuple)):
        return ",".join(str(x) for x in v)
    return v


def row_values(row: Mapping[str, Any], columns: list[str]) -> tuple[int, dict[str, float]]:
    """(env steps, {column: value}) of one metrics row: the values metrics.csv holds for it,
    read back from their canonical text, the empty cells left out."""
    values = {}
    for c in columns:
        text = runs.format_value(row.get(c, ""))
        if c not in NOT_LOGGED and text != "":
            values[c] = float(text)
    return int(row["env_steps"]), values


def wandb_logged_in(environ: Mapping[str, str], home: Path) -> bool:
    """Whether W&B has credentials for its host without asking: an API key or identity token
    file in the environment, or the host's entry in the netrc file (NETRC, ~/.netrc, ~/_netrc),
    which `wandb login` writes."""
    if environ.get("WANDB_API_KEY") or environ.get("WANDB_IDENTITY_TOKEN_FILE"):
        return True
    host = urlparse(environ.get("WANDB_BASE_URL") or WANDB_HOST).hostname
    candidates = ([Path(environ["NETRC"]).expanduser()] if environ.get("NETRC")
                  else [home / ".netrc", home / "_netrc"])
    for path in candidates:
        if path.is_file():
            try:
                return netrc.netrc(str(path)).authenticators(host) is not None
            except (OSError, netrc.NetrcParseError):
                return False
    return False


def wandb_mode(environ: Mapping[str, str], home: Path) -> str:
    """WANDB_MODE where the user set it, else online when logged in and offline otherwise."""
    return environ.get("WANDB_MODE") or (
        "online" if wandb_logged_in(environ, home) else "offline")


class TensorBoardLog:
    """One event file per element and start under OUT/tensorboard/point{P}-seed{S}, written
    with TensorBoard's own writer (no TensorFlow): the hyper-parameters first (in the first
    start's file only: TensorBoard drops every event at or past a step it meets again, so a
    resumed run's file must not go back to step 0), then a scalar per metrics column at each
    evaluation's env step."""

    def __init__(self, out: Path, run_config: dict, batch: list[tuple[int, int]]):
        from tensorboard.compat.proto import event_pb2
        from tensorboard.plugins.hparams import summary_v2
        from tensorboard.summary.writer.event_file_writer import EventFileWriter

        self._event = event_pb2.Event
        self._writers = {}
        for p, s in batch:
            name = element_name(p, s)
            folder = out / "tensorboard" / name
            resumed = any(folder.glob("events.out.tfevents.*"))
            writer = EventFileWriter(str(folder))
            if not resumed:
                hp = summary_v2.hparams_pb(hyperparameters(run_config, p, s), trial_id=name)
                writer.add_event(self._event(wall_time=time.time(), step=0, summary=hp))
            self._writers[(p, s)] = writer

    def log(self, key: tuple[int, int], step: int, values: dict[str, float]) -> None:
        from tensorboard.compat.proto import summary_pb2

        summary = summary_pb2.Summary(value=[summary_pb2.Summary.Value(tag=k, simple_value=v)
                                             for k, v in values.items()])
        writer = self._writers[key]
        writer.add_event(self._event(wall_time=time.time(), step=step, summary=summary))
        writer.flush()

    def close(self, failed: bool = False) -> None:
        for writer in self._writers.values():
            writer.close()


class WandbLog:
    """One W&B run per element, named point{P}-seed{S} and grouped by `group`, written under
    OUT/wandb. Each element's run id is kept in OUT/wandb/run_ids.json, so a resumed run goes on
    in the same W&B run."""

    def __init__(self, out: Path, run_config: dict, batch: list[tuple[int, int]], group: str,
                 environ: Mapping[str, str] | None = None):
        import wandb

        environ = os.environ if environ is None else environ
        self.mode = wandb_mode(environ, Path.home())
        self.folder = out / "wandb"
        ids = self._ids(batch)
        wanted = dict(console="off", silent=True, x_disable_stats=True,
                      x_disable_machine_info=True)
        known = getattr(wandb.Settings, "model_fields", {})
        settings = wandb.Settings(**{k: v for k, v in wanted.items() if k in known})
        self._runs = {}
        for p, s in batch:
            name = element_name(p, s)
            self._runs[(p, s)] = wandb.init(
                project=environ.get("WANDB_PROJECT", WANDB_PROJECT), group=group, name=name,
                id=ids[name], resume="allow", dir=str(out), mode=self.mode, job_type="train",
                config=hyperparameters(run_config, p, s), settings=settings,
                reinit="create_new")
            if self.mode == "online":  # W&B's own banner is silenced: say where each run is
                print(f"wandb: {name}: {self._runs[(p, s)].url}")

    def _ids(self, batch) -> dict[str, str]:
        """Each element's W&B run id: kept from an earlier start of this folder, else new."""
        path = self.folder / "run_ids.json"
        ids = runs.read_json(path) if path.is_file() else {}
        new = {element_name(p, s): uuid.uuid4().hex[:12] for p, s in batch
               if element_name(p, s) not in ids}
        if new:
            ids = {**ids, **new}
            runs.write_json(path, ids)
        return ids

    def log(self, key: tuple[int, int], step: int, values: dict[str, float]) -> None:
        self._runs[key].log({"env_steps": step, **values}, step=step)

    def close(self, failed: bool = False) -> None:
        """Finish the runs and wait for W&B's service to write (or upload) all they hold: a run
        file is complete only then, not when `finish` returns."""
        import wandb

        for run in self._runs.values():
            run.finish(exit_code=1 if failed else 0)
        wandb.teardown()
        if self.mode == "offline":
            print(f"wandb: offline runs in {self.folder}; upload them with "
                  f"`wandb sync {self.folder}/offline-run-*`")


class RunLogs:
    """The chosen backends of one run folder, opened at the first rows (when config.json is
    there), each fed every row as metrics.csv holds it."""

    def __init__(self, backends: tuple[str, ...], out: Path | str, group: str):
        self.backends, self.out, self.group = backends, Path(out), group
        self._logs: list[Any] | None = None

    def open(self) -> None:
        if self._logs is not None:
            return
        run_config = runs.read_json(self.out / "config.json")
        batch = RunSpec.from_json(run_config).batch
        self._logs = []
        for name in self.backends:
            log = (TensorBoardLog(self.out, run_config, batch) if name == "tensorboard"
                   else WandbLog(self.out, run_config, batch, self.group))
            self._logs.append(log)

    def __call__(self, rows: list[dict]) -> None:
        self.open()
        for row in rows:
            step, values = row_values(row, METRIC_COLUMNS + VALIDATION_COLUMNS)
            key = (int(row["point"]), int(row["seed"]))
            for log in self._logs:
                log.log(key, step, values)

    def close(self, failed: bool = False) -> None:
        for log in self._logs or []:
            log.close(failed)
        self._logs = None


def group_name(folder: Path | str) -> str:
    """The W&B group of a run folder: its name (a sweep's parts share their parent's)."""
    return Path(folder).resolve().name


def describe(backends: tuple[str, ...], out: Path | str) -> str:
    where = {"tensorboard": f"tensorboard --logdir {Path(out) / 'tensorboard'}",
             "wandb": f"W&B runs under {Path(out) / 'wandb'}"}
    return "; ".join(where[b] for b in backends)
