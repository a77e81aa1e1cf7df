"""A run folder: the resolved config, metrics.csv, TensorBoard events, checkpoints and plots.

Layout of ``<out>/``::

    config.yaml          every field of the config actually used
    run_info.json        command line, versions, device, threads, git commit, wall time
    metrics.csv          one row per finished iteration
    model_loss.csv       dynamics training loss per gradient step (iteration, step, loss)
    tb/                  TensorBoard events (``tensorboard --logdir <out>/tb``)
    checkpoint/          state after the last finished iteration (resume point)
    plots/               PNG learning curves, redrawn after every iteration

A checkpoint is written atomically after each iteration, so an interrupted run loses at most
the iteration in progress; ``metrics.csv`` is rewritten from the checkpoint on resume.
"""

from __future__ import annotations

import csv
import json
import os
import platform
import subprocess
import time
from pathlib import Path
from typing import Any

import torch

from mbrl_lib.hardware import cpu_features, cpu_model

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


class RunFolder:
    """Paths and writers of one run."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        self.checkpoint_dir = self.root / "checkpoint"
        self.plots_dir = self.root / "plots"
        self.metrics_path = self.root / "metrics.csv"
        self.loss_path = self.root / "model_loss.csv"
        self.config_path = self.root / "config.yaml"
        self.info_path = self.root / "run_info.json"
        self._tb = None

    def create(self, resume: bool) -> None:
        """Make the folder; refuse to overwrite a finished or started run unless resuming."""
        if not resume and self.checkpoint_dir.exists():
            raise FileExistsError(
                f"{self.root} already holds a run; resume it with --resume {self.root} "
                f"or choose another --out"
            )
        if resume and not (self.checkpoint_dir / "state.pt").exists():
            raise FileNotFoundError(
                f"--resume {self.root}: no checkpoint there (expected {self.checkpoint_dir / 'state.pt'})"
            )
        for d in (self.root, self.plots_dir):
            d.mkdir(parents=True, exist_ok=True)

    # ----------------------------------------------------------------- metrics
    def write_metrics(self, rows: list[dict[str, Any]]) -> None:
        columns = METRIC_COLUMNS + sorted({k for r in rows for k in r} - set(METRIC_COLUMNS))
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
        """Checkpoint first (the resume point), then the human-readable logs and plots."""
        from mbrl_lib.experiments.plots import save_run_plots

        self.save_checkpoint(state, buffers)
        self.write_metrics(rows)
        self.write_losses(losses)
        self.log_scalars(rows[-1])
        save_run_plots(self.root)

    # ------------------------------------------------------------- checkpoints
    def save_checkpoint(self, state: dict[str, Any], buffers: dict[str, Any]) -> None:
        """Write ``state`` (torch-serialisable) and the replay buffers, then swap them in atomically."""
        tmp = self.root / "checkpoint.tmp"
        if tmp.exists():
            _rmtree(tmp)
        tmp.mkdir(parents=True)
        for name, buf in buffers.items():
            buf.save(tmp / f"{name}.npz")
        torch.save(state, tmp / "state.pt")
        old = self.root / "checkpoint.old"
        if self.checkpoint_dir.exists():
            self.checkpoint_dir.rename(old)
        tmp.rename(self.checkpoint_dir)
        if old.exists():
            _rmtree(old)

    def load_checkpoint(self) -> dict[str, Any]:
        return torch.load(self.checkpoint_dir / "state.pt", weights_only=False)

    def buffer_path(self, name: str) -> Path:
        return self.checkpoint_dir / f"{name}.npz"

    # ---------------------------------------------------------------- run info
    def read_info(self) -> dict[str, Any]:
        return json.loads(self.info_path.read_text()) if self.info_path.exists() else {}

    def write_info(self, extra: dict[str, Any]) -> None:
        """run_info.json: versions and machine, plus ``extra`` (the runner passes the command
        lines and :func:`code_version` taken when the run started)."""
        import mujoco
        import numpy

        import mbrl_lib

        info = {
            "mbrl_lib": mbrl_lib.__version__,
            "python": platform.python_version(),
            "torch": torch.__version__,
            "mujoco": mujoco.__version__,
            "numpy": numpy.__version__,
            "cpu": cpu_model(),
            "cpu_features": cpu_features(),
            "hostname_cores": os.cpu_count(),
            "torch_threads": torch.get_num_threads(),
            "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
        }
        info.update(extra)
        self.info_path.write_text(json.dumps(info, indent=2) + "\n")


def _atomic_write_csv(path: Path, columns: list[str], rows: list[dict[str, Any]]) -> None:
    tmp = path.with_suffix(".tmp")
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


def _rmtree(path: Path) -> None:
    import shutil

    shutil.rmtree(path, ignore_errors=True)


def _git(*args: str) -> str | None:
    try:
        root = Path(__file__).resolve().parents[2]
        out = subprocess.run(["git", "-C", str(root), *args], capture_output=True, text=True, timeout=5)
        return out.stdout if out.returncode == 0 else None
    except (OSError, subprocess.SubprocessError):
        return None


def _git_commit() -> str | None:
    out = _git("rev-parse", "HEAD")
    return (out.strip() or None) if out is not None else None


def code_version() -> dict[str, Any]:
    """The library's git commit and whether its tracked files differ from it (None: not a checkout).

    Taken when a run STARTS: the code that runs is the code of that moment, whatever is
    committed by the time the run finishes.
    """
    status = _git("status", "--porcelain", "--untracked-files=no", "--", "mbrl_lib")
    return {"git_commit": _git_commit(),
            "git_dirty": None if status is None else bool(status.strip())}


def read_metrics(path: str | Path) -> list[dict[str, float]]:
    """Rows of a metrics.csv as dicts of floats (empty cells become NaN)."""
    with Path(path).open() as f:
        return [
            {k: (float(v) if v not in ("", None) else float("nan")) for k, v in row.items()}
            for row in csv.DictReader(f)
        ]
