"""A wall-clock budget for one invocation of a run: stop at the last iteration boundary that fits.

The loops ask :meth:`Budget.allows` before they start an iteration; the estimate comes from
the iterations already finished (see :func:`estimate_iteration_seconds`).
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field

from mbrl_lib.experiments.config import ExperimentConfig

SAFETY = 1.15
"""The next iteration is started only if 1.15 x its estimated time fits in the budget."""


@dataclass
class Budget:
    """Wall-clock budget of one invocation; the loops ask it before starting an iteration."""

    hours: float | None = None
    started: float = field(default_factory=time.monotonic)
    stopped_before: int | None = None
    """The iteration it refused to start (None while it has refused none)."""
    reason: str = ""

    def left_seconds(self) -> float:
        return float("inf") if self.hours is None else self.hours * 3600 - (time.monotonic() - self.started)

    def allows(self, cfg: ExperimentConfig, iteration: int, rows: list[dict]) -> bool:
        """Whether iteration ``iteration`` is expected to end within the budget."""
        if self.hours is None:
            return True
        need = estimate_iteration_seconds(cfg, rows) * SAFETY
        left = self.left_seconds()
        if need <= left:
            return True
        self.stopped_before = iteration
        self.reason = (f"the time budget of {self.hours:g} h leaves {max(left, 0) / 60:.1f} min, and "
                       f"iteration {iteration} is estimated at {need / 60:.1f} min")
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


__all__ = ["Budget", "estimate_iteration_seconds", "SAFETY"]
