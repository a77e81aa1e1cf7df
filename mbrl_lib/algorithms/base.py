"""What an algorithm is to the run that drives it: one iteration at a time, with its state.

The skeleton of a run (:func:`mbrl_lib.experiments.skeleton.run_iterations`) resumes, asks the
time budget, calls :meth:`Algorithm.iteration`, checkpoints and logs; an algorithm owns its
models, buffers and per-step model losses, and returns each iteration's metrics row. An
algorithm whose iteration is data collection followed by work that does not touch the
environment (MPC: collect with the planner, then train and evaluate) can split it
(:attr:`Algorithm.splits_iterations`), so that a time budget can stop the run between the two.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from pathlib import Path
from typing import Any, Protocol

from mbrl_lib.clock import Stopwatch
from mbrl_lib.configs import ExperimentConfig


class CheckpointView(Protocol):
    """What :meth:`Algorithm.restore` reads of a checkpoint."""

    state: dict[str, Any]
    """The dict that :meth:`Algorithm.state` gave (with the skeleton's entries)."""

    def file(self, name: str) -> Path:
        """A file stored beside the state (``buffer.npz`` for the replay buffer)."""


class Algorithm(ABC):
    """What the skeleton needs of an algorithm (MPC with data aggregation, MBPO)."""

    env_steps: int = 0
    """Real environment steps collected so far."""
    losses: list[tuple[int, int, float]]
    """Dynamics training loss per gradient step: (iteration, global step, loss)."""

    splits_iterations: bool = False
    """Whether :meth:`collect` and :meth:`finish` make up :meth:`iteration` (see the module
    docstring); the algorithm's :meth:`state` and :meth:`buffers` between the two must be all
    that :meth:`finish` needs, together with what :meth:`collect` returned."""

    @abstractmethod
    def iteration(self, it: int, clock: Stopwatch) -> dict[str, Any]:
        """Run iteration ``it``; return its metrics row (``iteration``, ``eval_return``, ...)."""

    def collect(self, it: int) -> dict[str, Any]:
        """The first half of iteration ``it`` (when :attr:`splits_iterations`): gather its data
        into the buffers; returns what :meth:`finish` needs of it (plain numbers, they go into
        a checkpoint), including ``seconds``, the time the half took."""
        raise NotImplementedError

    def finish(self, it: int, collected: dict[str, Any], clock: Stopwatch) -> dict[str, Any]:
        """The second half of iteration ``it``: everything after :meth:`collect`; returns the
        metrics row as :meth:`iteration` does."""
        raise NotImplementedError

    @abstractmethod
    def state(self) -> dict[str, Any]:
        """The algorithm's part of a checkpoint (torch-serialisable)."""

    @abstractmethod
    def buffers(self) -> dict[str, Any]:
        """Replay buffers to checkpoint, by name (each has ``save(path)``)."""

    @abstractmethod
    def restore(self, checkpoint: CheckpointView) -> None:
        """Load :meth:`state` and :meth:`buffers` from a checkpoint."""

    @abstractmethod
    def advice(self, cfg: ExperimentConfig) -> str:
        """What to try when the run diverges (a sentence)."""

    def inherit_run_info(self, info: dict[str, Any]) -> None:
        """On a resume, before :meth:`run_info`: take over what the run's earlier segments
        decided and recorded in ``info`` (run_info.json), e.g. the planning kernels of the MPC
        loop, so that the run goes on as it started; nothing by default."""
        return None

    def run_info(self) -> dict[str, Any]:
        """What run_info.json records of the algorithm when a segment starts: top-level entries,
        and under ``segment`` the segment's own (the MPC loop: what a planning decision costs
        and the dtype and kernels it plans in here); nothing by default."""
        return {}

    def summary(self, row: dict[str, Any]) -> str:
        """One line per iteration for ``progress=false`` runs."""
        return (f"eval_return {row['eval_return']:.2f} +- {row['eval_return_std']:.2f}, "
                f"env_steps {row['env_steps']}, {row['iter_seconds']:.0f} s")


__all__ = ["Algorithm", "CheckpointView"]
