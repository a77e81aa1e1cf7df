"""A run folder: the resolved config, metrics.csv, TensorBoard events, checkpoints and plots.

Layout of ``<out>/``::

    config.yaml          every field of the config actually used
    run_info.json        written at the start and after every iteration: the original command,
                         every resume, and per segment (one invocation of ``mbrl run``) the code
                         version, machine, threads, start, end and iterations done
    metrics.csv          one row per finished iteration
    model_loss.csv       dynamics training loss per gradient step (iteration, step, loss)
    tb/                  TensorBoard events (``tensorboard --logdir <out>/tb``)
    checkpoints/000007/  state after iteration 7: state.pt, buffer.npz and MANIFEST.json
                         (size and SHA-256 of each file); the one before is kept as a fallback
    checkpoints/000008-collected/
                         written only when a time budget stops an MPC run between the data
                         collection of iteration 8 and its training: the state after iteration
                         7 with iteration 8's data in the buffer (resume trains and evaluates)
    plots/               PNG learning curves, redrawn after every iteration (by the loop)

A checkpoint is written into a hidden temporary folder, every file fsynced, then published by
one atomic rename to its numbered name. A folder with a numbered name is therefore complete,
and its manifest tells whether its bytes are still the ones written: resume loads the newest
checkpoint whose files match their checksums, says which file is damaged when one does not,
and falls back to the one before. An interrupted run loses at most the iteration in progress.
Checkpoints are ordered by the point of the run they hold: ``000008-collected`` comes after
``000007`` and before ``000008``.
"""

from __future__ import annotations

import contextlib
import csv
import errno
import hashlib
import io
import json
import os
import platform
import shutil
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from mbrl_lib.experiments.signals import critical
from mbrl_lib.hardware import cpu_family_model, cpu_features, cpu_model

METRIC_COLUMNS = [
    "iteration",
    "env_steps",
    "dynamics_loss",
    "eval_return",
    "eval_return_std",
    "eval_ep_len",
    "train_return",
    "buffer_size",
    "iter_seconds",
    "wall_seconds",
]

EVAL_STAT_COLUMNS = ["eval_return_min", "eval_return_max"]
"""Recorded since the reproduction of the first assignment's statistics (older runs lack them)."""

RUN_FILES = ("config.yaml", "metrics.csv", "run_info.json")
"""Any of these in a folder means it holds a run that a new run must not write over."""

MANIFEST = "MANIFEST.json"
KEEP_CHECKPOINTS = 2
"""The newest checkpoint and the one before it (the fallback if the newest is damaged)."""


class CheckpointError(RuntimeError):
    """No checkpoint of a run folder could be loaded (each damaged file is named)."""


class StorageError(RuntimeError):
    """Writing the run folder failed (a full disk, a read-only filesystem, no permission).

    Its message names the file, the error, the last verified checkpoint and how to continue;
    ``mbrl run`` prints it as one line and exits with status 2. The writer that failed has
    removed its temporary file or folder, and no verified checkpoint was deleted.
    """


STORAGE_ERRNOS = {errno.ENOSPC: "free some space", errno.EDQUOT: "free some space or raise the quota",
                  errno.EROFS: "make the filesystem writable", errno.EACCES: "make the folder writable",
                  errno.EPERM: "make the folder writable", errno.EFBIG: "free some space",
                  errno.EIO: "check the disk"}
"""The errors of a write that the user can fix, and what to do about each."""


def is_storage_error(err: BaseException) -> bool:
    return isinstance(err, OSError) and err.errno in STORAGE_ERRNOS


@contextlib.contextmanager
def _removed_on_failure(*paths: Path):
    """Remove ``paths`` (files or folders, a write's temporary ones) if the block fails."""
    try:
        yield
    except BaseException:
        for path in paths:
            with contextlib.suppress(OSError):
                shutil.rmtree(path) if path.is_dir() else path.unlink(missing_ok=True)
        raise


@contextlib.contextmanager
def writing(path: Path):
    """Name ``path`` in an OSError of the block that names no file (a write into an open file,
    as numpy, torch and matplotlib make, reports ENOSPC without one)."""
    try:
        yield
    except OSError as err:
        if err.filename is None and err.errno is not None:
            raise OSError(err.errno, err.strerror, str(path)) from err
        raise


COLLECTED_SUFFIX = "-collected"
"""Name suffix of a checkpoint taken inside an iteration, after its data collection."""


def checkpoint_name(iteration: int, collected: bool = False) -> str:
    """``000007`` (after iteration 7), ``000008-collected`` (iteration 8's data collected)."""
    return f"{iteration:06d}{COLLECTED_SUFFIX if collected else ''}"


def _checkpoint_order(name: str) -> tuple[int, int] | None:
    """Sort key of a published checkpoint folder name (later point of the run = larger); None
    for anything else (temporary folders, stray files)."""
    number, _, rest = name.partition("-")
    if len(number) != 6 or not number.isdigit() or (rest and "-" + rest != COLLECTED_SUFFIX):
        return None
    return int(number), 0 if rest else 1


@dataclass(frozen=True)
class Checkpoint:
    """A verified checkpoint: its folder, the last complete iteration and the loaded ``state.pt``.

    A checkpoint taken after the data collection of iteration k (``collected == k``) has
    ``iteration == k - 1``: iteration k is the next to finish, and its data is in the buffer.
    """

    path: Path
    iteration: int
    state: dict[str, Any]

    @property
    def collected(self) -> int | None:
        """The iteration whose data collection this checkpoint holds, or None."""
        pending = self.state.get("collected")
        return None if pending is None else int(pending["iteration"])

    def file(self, name: str) -> Path:
        """A file stored beside ``state.pt`` (``buffer.npz`` for the replay buffer)."""
        return self.path / name


class RunFolder:
    """Paths and writers of one run."""

    def __init__(self, root: str | Path, plots: bool = True, log: bool = True) -> None:
        self.root = Path(root)
        self.plots = bool(plots)   # redraw plots/*.png after every iteration
        self.log = bool(log)       # print one line per iteration (when there is no progress bar)
        self.checkpoints_dir = self.root / "checkpoints"
        self.legacy_checkpoint_dir = self.root / "checkpoint"   # written before versioned checkpoints
        self.plots_dir = self.root / "plots"
        self.metrics_path = self.root / "metrics.csv"
        self.loss_path = self.root / "model_loss.csv"
        self.config_path = self.root / "config.yaml"
        self.info_path = self.root / "run_info.json"
        self._tb = None
        self._paused_at_start = 0.0

    def storage_error(self, err: OSError) -> StorageError:
        """``err`` (a failed write into this folder) as a :class:`StorageError` that names the
        file, the error, the last verified checkpoint and how to continue."""
        name = errno.errorcode.get(err.errno, str(err.errno))
        where = err.filename or self.root
        newest = next((f for f in self.checkpoint_folders() if verify_checkpoint(f) is None), None)
        kept = (f"the last verified checkpoint is {newest}" if newest is not None
                else "the run has no checkpoint yet, so a resume starts it from iteration 0")
        advice = STORAGE_ERRNOS.get(err.errno, "fix the cause")
        if not self.config_path.exists():        # the run never started: nothing to resume
            return StorageError(f"cannot write {where}: {err.strerror or err} ({name}); the run did not "
                                f"start. To run it, {advice} and give the same command again")
        return StorageError(f"cannot write {where}: {err.strerror or err} ({name}); {kept}. "
                            f"To continue, {advice} and run: mbrl run --resume {self.root}")

    def holds_run(self) -> bool:
        return any((self.root / name).exists() for name in RUN_FILES)

    def create(self, resume: bool) -> None:
        """Make the folder; a new run never writes into a folder that holds one."""
        if not resume and self.holds_run():
            found = [name for name in RUN_FILES if (self.root / name).exists()]
            raise FileExistsError(
                f"{self.root} already holds a run ({', '.join(found)}): continue it with "
                f"--resume {self.root}, or give a fresh folder with --out"
            )
        if resume and not self.config_path.exists():
            raise FileNotFoundError(f"--resume {self.root}: no config.yaml there; is it a run folder?")
        for d in (self.root, self.plots_dir):
            d.mkdir(parents=True, exist_ok=True)

    # ----------------------------------------------------------------- metrics
    def write_metrics(self, rows: list[dict[str, Any]]) -> None:
        first = METRIC_COLUMNS + EVAL_STAT_COLUMNS
        columns = first + sorted({k for r in rows for k in r} - set(first))
        _atomic_write_csv(self.metrics_path, columns, rows)

    def write_losses(self, losses: list[tuple[int, int, float]]) -> None:
        _atomic_write_csv(
            self.loss_path,
            ["iteration", "step", "loss"],
            [{"iteration": i, "step": s, "loss": loss} for i, s, loss in losses],
        )

    def tensorboard(self):
        """A TensorBoard ``SummaryWriter`` writing into ``tb/`` (created on first use)."""
        if self._tb is None:
            from torch.utils.tensorboard import SummaryWriter

            self._tb = SummaryWriter(log_dir=str(self.root / "tb"))
        return self._tb

    def log_scalars(self, row: dict[str, Any]) -> None:
        with writing(self.root / "tb"):
            tb = self.tensorboard()
            step = int(row["iteration"])
            for key, value in row.items():
                if key != "iteration" and isinstance(value, (int, float)) and value == value:
                    tb.add_scalar(key, value, step)
            tb.flush()

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
            self._tb = None

    def end_iteration(self, state: dict[str, Any], buffers: dict[str, Any], rows: list[dict[str, Any]],
                      losses: list[tuple[int, int, float]]) -> None:
        """Checkpoint first (the resume point), then the human-readable logs."""
        self.save_checkpoint(int(state["iteration"]), state, buffers)
        self.write_metrics(rows)
        self.write_losses(losses)
        self.log_scalars(rows[-1])
        self.update_info(iterations_done=len(rows), tb_logged_iteration=int(rows[-1]["iteration"]))

    def catch_up_tensorboard(self, rows: list[dict[str, Any]]) -> None:
        """On resume: log the iterations a kill kept from reaching TensorBoard."""
        logged = self.read_info().get("tb_logged_iteration", -1)
        for row in rows:
            if int(row["iteration"]) > logged:
                self.log_scalars(row)

    # ------------------------------------------------------------- checkpoints
    def save_checkpoint(self, iteration: int, state: dict[str, Any], buffers: dict[str, Any],
                        collected: bool = False) -> Path:
        """Write ``state`` and the replay buffers as checkpoint ``iteration`` and publish it.

        Files go to a hidden temporary folder and are fsynced with their checksums; one rename
        publishes the folder; only then are checkpoints older than the previous one deleted.
        ``collected``: the checkpoint holds iteration ``iteration``'s data collection only (its
        ``state["iteration"]`` is ``iteration - 1``); it is named ``<iteration>-collected``.
        """
        self.checkpoints_dir.mkdir(parents=True, exist_ok=True)
        name = checkpoint_name(iteration, collected)
        final = self.checkpoints_dir / name
        tmp = self.checkpoints_dir / f".tmp-{name}"
        for stale in (tmp, final):        # leftovers of a write that a kill interrupted
            if stale.exists():
                shutil.rmtree(stale)
        # a stop signal waits for the end of the block; a failed write removes what it began
        with critical(), _removed_on_failure(tmp):
            tmp.mkdir()
            for name, buf in buffers.items():
                with writing(final / f"{name}.npz"):
                    buf.save(tmp / f"{name}.npz")
            # serialized in memory, written as plain bytes: a full disk is then an OSError that
            # names the file (torch.save straight to a path reports a bare RuntimeError)
            data = io.BytesIO()
            torch.save(state, data)
            with writing(final / "state.pt"):
                (tmp / "state.pt").write_bytes(data.getbuffer())
            files = sorted(p.name for p in tmp.iterdir())
            for name in files:
                _fsync_file(tmp / name)
            manifest = {"iteration": int(state["iteration"]),
                        **({"collected": iteration} if collected else {}),
                        "files": {name: {"bytes": (tmp / name).stat().st_size, "sha256": _sha256(tmp / name)}
                                  for name in files}}
            with writing(final / MANIFEST):
                (tmp / MANIFEST).write_text(json.dumps(manifest, indent=1) + "\n")
            _fsync_file(tmp / MANIFEST)
            _fsync_dir(tmp)
            os.rename(tmp, final)             # the one atomic step that publishes it
            _fsync_dir(self.checkpoints_dir)
            problem = verify_checkpoint(final)
            if problem:
                raise CheckpointError(f"the checkpoint just written is damaged: {problem}")
            # only now, with its successor verified, may an older checkpoint go
            self._prune(KEEP_CHECKPOINTS)
            if self.legacy_checkpoint_dir.exists():
                shutil.rmtree(self.legacy_checkpoint_dir)
        return final

    def checkpoint_folders(self) -> list[Path]:
        """Published checkpoint folders, the latest point of the run first."""
        if not self.checkpoints_dir.exists():
            return []
        found = [p for p in self.checkpoints_dir.iterdir() if p.is_dir() and _checkpoint_order(p.name)]
        return sorted(found, key=lambda p: _checkpoint_order(p.name), reverse=True)

    def has_checkpoint(self) -> bool:
        return bool(self.checkpoint_folders()) or (self.legacy_checkpoint_dir / "state.pt").exists()

    def load_checkpoint(self) -> Checkpoint | None:
        """The newest checkpoint whose files match their manifest; None if the run has none.

        A damaged checkpoint is reported on stderr (which file, what is wrong) and the one
        before it is tried; :class:`CheckpointError` if every one is damaged.
        """
        problems = []
        for folder in self.checkpoint_folders():
            problem = verify_checkpoint(folder)
            if problem is None:
                try:
                    state = torch.load(folder / "state.pt", weights_only=False)
                except Exception as err:  # noqa: BLE001 - any unreadable pickle is a damaged file
                    problem = f"{folder / 'state.pt'}: cannot be read ({type(err).__name__}: {err})"
                else:
                    if problems:
                        print(f"resuming from the previous checkpoint {folder}", file=sys.stderr)
                    return Checkpoint(folder, int(state["iteration"]), state)
            print(f"damaged checkpoint: {problem}", file=sys.stderr)
            problems.append(problem)
        legacy = self.legacy_checkpoint_dir / "state.pt"
        if legacy.exists():       # unversioned checkpoint of an older mbrl_lib: no checksums
            try:
                state = torch.load(legacy, weights_only=False)
            except Exception as err:  # noqa: BLE001
                problems.append(f"{legacy}: cannot be read ({type(err).__name__}: {err})")
            else:
                return Checkpoint(self.legacy_checkpoint_dir, int(state["iteration"]), state)
        if problems:
            raise CheckpointError(f"{self.root}: no undamaged checkpoint to resume from ("
                                  + "; ".join(problems) + ")")
        return None

    def _prune(self, keep: int) -> None:
        for folder in self.checkpoint_folders()[keep:]:
            shutil.rmtree(folder)
        for stale in self.checkpoints_dir.glob(".tmp-*"):
            shutil.rmtree(stale)

    def keep_only_latest_checkpoint(self) -> None:
        """Before committing an unfinished run: only the newest (verified) checkpoint stays."""
        if self.checkpoint_folders():
            self._prune(1)

    def discard_checkpoints(self) -> None:
        """A finished run needs no resume point (its logs, config and plots stay)."""
        for path in (self.checkpoints_dir, self.legacy_checkpoint_dir):
            if path.exists():
                shutil.rmtree(path)

    # ---------------------------------------------------------------- run info
    def read_info(self) -> dict[str, Any]:
        return json.loads(self.info_path.read_text()) if self.info_path.exists() else {}

    def start_segment(self, command: str, code: dict[str, Any], device: str, config_sha256: str,
                      start_iteration: int, budget_hours: float | None, task_revision: int = 1,
                      behaviour: dict[str, Any] | None = None) -> None:
        """Record, before any work, that an invocation of the run starts (or resumes) here
        (``behaviour``: the fingerprint of the code that runs, :mod:`mbrl_lib.experiments.fingerprint`)."""
        import mujoco
        import numpy

        import mbrl_lib
        from mbrl_lib.clock import stopped_seconds

        info = self.read_info()
        segment = {
            "command": command, **code, "cpu": cpu_model(), "cpu_family_model": cpu_family_model(),
            "cpu_features": cpu_features(), "host": platform.node(), "torch_threads": torch.get_num_threads(), "device": device,
            "started": _now(), "ended": None, "start_iteration": start_iteration,
            "iterations_done": start_iteration, "budget_hours": budget_hours, "stopped": "running",
            "task_revision": task_revision,
        }
        if behaviour is not None:
            segment["behaviour"] = behaviour
        self._paused_at_start = stopped_seconds()    # a queue runs many runs in one process
        segments = [*info.get("segments", []), segment]
        commands = [*info.get("commands", []), command]
        info.update({
            "mbrl_lib": mbrl_lib.__version__, "python": platform.python_version(),
            "torch": torch.__version__, "mujoco": mujoco.__version__, "numpy": numpy.__version__,
            "cpu": cpu_model(), "cpu_features": cpu_features(), "hostname_cores": os.cpu_count(),
            "torch_threads": torch.get_num_threads(), "device": device,
            **code,                          # the newest segment's; every segment's below
            "code_versions": [*info.get("code_versions", []), code],
            "command": commands[0],          # the first command made the run; later ones resumed it
            "commands": commands,
            "config_sha256": info.get("config_sha256", config_sha256),
            # the task definition the run started on (a resume on a newer one is refused)
            "task_revision": info.get("task_revision", task_revision),
            "segments": segments,
            "machines": sorted({_machine(s) for s in segments}),
        })
        info.setdefault("iterations_done", start_iteration)
        self._write_info(info)

    def update_info(self, segment: dict[str, Any] | None = None, **values: Any) -> None:
        """Merge ``values`` into run_info.json and mark the current segment's progress.

        ``segment``: entries that belong to this invocation only (for example the planning dtype
        that ``auto`` chose on this machine), merged into the current segment's record.
        """
        info = self.read_info()
        info.update(values)
        if info.get("segments"):
            seg = info["segments"][-1]
            seg["ended"] = _now()
            if "iterations_done" in values:
                seg["iterations_done"] = values["iterations_done"]
            seg.update(segment or {})
        self._write_info(info)

    def end_segment(self, stopped: str, wall_seconds: float | None, invocation_seconds: float,
                    signal: str | None = None) -> None:
        """``stopped``: finished, budget, signal (with the ``signal``'s name: SIGTERM, SIGINT),
        diverged, storage error or error. ``invocation_seconds`` leaves out the time the process
        spent stopped (SIGSTOP), which is recorded apart as ``paused_seconds``."""
        from mbrl_lib.clock import stopped_seconds

        info = self.read_info()
        if info.get("segments"):
            seg = info["segments"][-1]
            seg.update(ended=_now(), stopped=stopped, seconds=round(invocation_seconds, 1))
            if signal is not None:
                seg["signal"] = signal
            paused = stopped_seconds() - self._paused_at_start
            if paused > 0:
                seg["paused_seconds"] = round(paused, 1)
        info.update(this_invocation_seconds=round(invocation_seconds, 1), written=_now())
        if wall_seconds is not None:
            info["wall_seconds"] = round(wall_seconds, 1)
        self._write_info(info)

    def _write_info(self, info: dict[str, Any]) -> None:
        info["written"] = _now()
        tmp = self.info_path.with_suffix(".tmp")
        with critical(), _removed_on_failure(tmp), writing(self.info_path):
            tmp.write_text(json.dumps(info, indent=2) + "\n")
            os.replace(tmp, self.info_path)


def verify_checkpoint(folder: Path) -> str | None:
    """None when every file of the checkpoint folder matches its manifest, else what is wrong."""
    manifest_path = folder / MANIFEST
    try:
        manifest = json.loads(manifest_path.read_text())
        files = manifest["files"]
    except (OSError, ValueError, KeyError, TypeError) as err:
        return f"{manifest_path}: missing or unreadable ({type(err).__name__})"
    for name, expected in files.items():
        path = folder / name
        if not path.exists():
            return f"{path}: missing"
        size = path.stat().st_size
        if size != expected["bytes"]:
            return f"{path}: {size} bytes, the manifest says {expected['bytes']} (truncated?)"
        if _sha256(path) != expected["sha256"]:
            return f"{path}: its SHA-256 differs from the manifest's (the bytes were changed)"
    return None


def config_digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _machine(segment: dict[str, Any]) -> str:
    return f"{segment.get('cpu', '?')} [{' '.join(segment.get('cpu_features') or [])}] on {segment.get('host', '?')}"


def _now() -> str:
    return time.strftime("%Y-%m-%dT%H:%M:%S%z")


def _sha256(path: Path) -> str:
    h = hashlib.sha256()
    with path.open("rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def _fsync_file(path: Path) -> None:
    with path.open("rb+") as f:
        os.fsync(f.fileno())


def _fsync_dir(path: Path) -> None:
    fd = os.open(path, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def _atomic_write_csv(path: Path, columns: list[str], rows: list[dict[str, Any]]) -> None:
    tmp = path.with_suffix(".tmp")
    with critical(), _removed_on_failure(tmp), writing(path):
        with tmp.open("w", newline="") as f:
            writer = csv.DictWriter(f, fieldnames=columns, extrasaction="ignore")
            writer.writeheader()
            for row in rows:
                writer.writerow({k: _fmt(row.get(k, "")) for k in columns})
        tmp.replace(path)


def _fmt(value: Any) -> Any:
    if isinstance(value, float):
        return f"{value:.6g}"
    return value


def read_metrics(path: str | Path) -> list[dict[str, float]]:
    """Rows of a metrics.csv as dicts of floats (empty cells become NaN)."""
    with Path(path).open() as f:
        return [
            {k: (float(v) if v not in ("", None) else float("nan")) for k, v in row.items()}
            for row in csv.DictReader(f)
        ]
