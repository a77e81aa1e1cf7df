"""A wall-clock budget for one invocation of a run: stop at the last iteration boundary that fits.

The loops ask :meth:`Budget.allows` before they start an iteration; the estimate comes from
the iterations already finished (see :func:`estimate_iteration_seconds`), rescaled when they
ran on another machine, and before any is finished from a probe of this machine's planning
(both from :mod:`mbrl_lib.experiments.pace`, handed in by the runner). An MPC iteration
is asked about in two parts, its data collection and the rest (training, evaluation), so that
a run can also stop between them (see :mod:`mbrl_lib.experiments.skeleton`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

from mbrl_lib import clock
from mbrl_lib.configs import ExperimentConfig

SAFETY = 1.15
"""The next iteration is started only if 1.15 x its estimated time fits in the budget."""


@dataclass
class Budget:
    """Wall-clock budget of one invocation; the loops ask it before starting an iteration."""

    hours: float | None = None
    started: float = field(default_factory=clock.now)
    stopped_before: int | None = None
    """The iteration it refused to start or to finish (None while it has refused none)."""
    stopped_after_collection: int | None = None
    """The iteration whose training and evaluation it refused, its data being collected."""
    reason: str = ""
    rescale: Callable[[list[dict]], tuple[float, str]] | None = None
    """(factor, what it rests on) for an estimate from the last of these rows, which may have
    been measured on another machine (:class:`~mbrl_lib.experiments.pace.PlanningPace`)."""
    first_iteration: Callable[[], float] | None = None
    """Seconds the first iteration should take here while none is finished (None: unknown)."""

    def left_seconds(self) -> float:
        return float("inf") if self.hours is None else self.hours * 3600 - (clock.now() - self.started)

    def allows(self, cfg: ExperimentConfig, iteration: int, rows: list[dict], part: str = "whole") -> bool:
        """Whether iteration ``iteration`` (``part``: ``whole``, or its ``collect`` or ``rest``
        half) is expected to end within the budget."""
        if self.hours is None:
            return True
        whole = estimate_iteration_seconds(cfg, rows)
        collect = estimate_collection_seconds(cfg, rows)
        basis, what = "", None
        if rows and self.rescale is not None:
            factor, basis = self.rescale(rows)
            whole, collect = whole * factor, collect * factor
        if not rows and self.first_iteration is not None:
            # nothing measured yet: every part is asked about as the whole iteration, so that
            # a first iteration that cannot fit is refused before its data collection
            estimate = self.first_iteration()
            basis = " (from one evaluation step timed on this machine, full-length episodes)"
            what = f"iteration {iteration}"
        else:
            estimate = {"whole": whole, "collect": collect, "rest": max(whole - collect, 0.0)}[part]
        need = estimate * SAFETY
        left = self.left_seconds()
        if need <= left:
            return True
        self.stopped_before = iteration
        if part == "rest":
            self.stopped_after_collection = iteration
        what = what or {"whole": f"iteration {iteration}", "collect": f"the data collection of iteration {iteration}",
                        "rest": f"the training and evaluation of iteration {iteration}"}[part]
        self.reason = (f"the time budget of {self.hours:g} h leaves {max(left, 0) / 60:.1f} min, and "
                       f"{what} is estimated at {need / 60:.1f} min{basis}")
        return False


def estimate_iteration_seconds(cfg: ExperimentConfig, rows: list[dict]) -> float:
    """Seconds the next iteration should take, from the last finished one (0 if none is known).

    An MPC run's iteration 0 collects random data, which costs nothing next to planning, so
    after it the cost of planning ``batch_size`` collection steps is estimated from its
    evaluation, which plans too (seconds per evaluation step x collection steps).
    """
    if not rows:
        return 0.0
    last = rows[-1]
    seconds = float(last.get("iter_seconds", 0.0))
    if cfg.algorithm == "mpc" and int(last["iteration"]) == 0 and cfg.batch_size > 0:
        eval_seconds = float(last.get("eval_seconds", float("nan")))
        eval_steps = cfg.num_eval_trajectories * float(last.get("eval_ep_len", float("nan")))
        if eval_seconds == eval_seconds and eval_steps == eval_steps and eval_steps > 0:
            seconds += eval_seconds * cfg.batch_size / eval_steps
        else:
            seconds *= 2
    return seconds


def estimate_collection_seconds(cfg: ExperimentConfig, rows: list[dict]) -> float:
    """Seconds the data collection of the next iteration should take (0 if none is known).

    From the last finished iteration's ``collect_seconds``; after iteration 0 (random data) from
    its evaluation, as in :func:`estimate_iteration_seconds`. Capped at the whole iteration's
    estimate.
    """
    if not rows:
        return 0.0
    whole = estimate_iteration_seconds(cfg, rows)
    last = rows[-1]
    if cfg.algorithm == "mpc" and int(last["iteration"]) == 0 and cfg.batch_size > 0:
        seconds = whole - float(last.get("iter_seconds", 0.0)) + float(last.get("collect_seconds", 0.0))
    else:
        seconds = float(last.get("collect_seconds", float("nan")))
    return min(seconds, whole) if seconds == seconds else whole


__all__ = ["Budget", "estimate_collection_seconds", "estimate_iteration_seconds", "SAFETY"]
