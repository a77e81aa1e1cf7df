"""The iteration skeleton every algorithm runs in: resume, budget, iterate, checkpoint, log.

    restore the newest verified checkpoint (when resuming)
    for each remaining iteration:
        stop here if the time budget cannot fit it
        row = algorithm.iteration(it)          # collect, fit, update, evaluate: the algorithm's
        checkpoint (the resume point), then metrics.csv, model_loss.csv, TensorBoard, plots

An algorithm whose iteration is data collection followed by work that does not touch the
environment (MPC: collect with the planner, then train and evaluate) can split it
(:attr:`Algorithm.splits_iterations`): the budget is then asked before each half, and when the
collection fits but the rest does not, the run stops between the two with a checkpoint of the
collected data (``<k>-collected``), from which a resume trains and evaluates. The 5,000
evaluation steps of a CEM-4 cheetah iteration took 55 min on one AVX2 core, and its collection
plans as many steps again: without the split, a working session shorter than the two together
could never finish one.

An algorithm (:class:`Algorithm`) owns its models, buffers and the per-step model losses; the
skeleton owns the metrics rows, the clock and everything written to the run folder. A
:class:`~mbrl_lib.errors.NumericalError` inside an iteration stops the run with the iteration
and the algorithm's advice added; the folder keeps the checkpoint of the last complete one.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from typing import Any

from tqdm.auto import tqdm

from mbrl_lib.errors import NumericalError
from mbrl_lib.experiments.budget import Budget
from mbrl_lib.experiments.common import Stopwatch
from mbrl_lib.experiments.config import ExperimentConfig
from mbrl_lib.experiments.plots import save_run_plots
from mbrl_lib.experiments.run_folder import Checkpoint, RunFolder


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
    def restore(self, checkpoint: Checkpoint) -> None:
        """Load :meth:`state` and :meth:`buffers` from a checkpoint."""

    @abstractmethod
    def advice(self, cfg: ExperimentConfig) -> str:
        """What to try when the run diverges (a sentence)."""

    def summary(self, row: dict[str, Any]) -> str:
        """One line per iteration for ``progress=false`` runs."""
        return (f"eval_return {row['eval_return']:.2f} +- {row['eval_return_std']:.2f}, "
                f"env_steps {row['env_steps']}, {row['iter_seconds']:.0f} s")


def run_iterations(cfg: ExperimentConfig, folder: RunFolder, algorithm: Algorithm,
                   checkpoint: Checkpoint | None = None, budget: Budget | None = None) -> list[dict]:
    """Run (or resume from ``checkpoint``) the iterations of ``cfg``; returns the metrics rows."""
    rows: list[dict] = []
    start, wall = 0, 0.0
    pending: dict[str, Any] | None = None     # a collection done in an earlier invocation
    if checkpoint is not None:
        state = checkpoint.state
        algorithm.restore(checkpoint)
        rows, algorithm.losses = state["rows"], state["losses"]
        start, algorithm.env_steps, wall = state["iteration"] + 1, state["env_steps"], state["wall_seconds"]
        pending = state.get("collected")
        if pending is not None and int(pending["iteration"]) != start:
            raise ValueError(f"{checkpoint.path}: holds the collection of iteration {pending['iteration']} "
                             f"but ends iteration {start - 1}; the checkpoint is inconsistent")
        if start >= cfg.num_iters:
            print(f"{folder.root}: all {cfg.num_iters} iterations are done already")
            return rows
        folder.catch_up_tensorboard(rows)
    budget = budget or Budget()
    clock = Stopwatch(wall)
    outer = tqdm(range(start, cfg.num_iters), desc=cfg.name, unit="iter", disable=not cfg.progress,
                 initial=start, total=cfg.num_iters)
    for it in outer:
        iter_clock = Stopwatch()
        earlier = 0.0                          # seconds of this iteration spent in an earlier invocation
        try:
            collected: dict[str, Any] | None = None    # the first half of a split iteration
            resumed = pending is not None and int(pending["iteration"]) == it
            if resumed:
                collected, pending = pending["info"], None
                earlier = float(collected["seconds"])
            elif algorithm.splits_iterations:
                if not budget.allows(cfg, it, rows, part="collect"):
                    break
                collected = algorithm.collect(it)
            elif not budget.allows(cfg, it, rows):
                break
            if collected is None:
                row = algorithm.iteration(it, clock)
            elif budget.allows(cfg, it, rows, part="rest"):
                row = algorithm.finish(it, collected, clock)
            else:
                if not resumed:     # stop between the halves: the collected data is the resume point
                    folder.save_checkpoint(
                        it, {"iteration": it - 1, "env_steps": algorithm.env_steps,
                             "wall_seconds": clock.total, "rows": rows, "losses": algorithm.losses,
                             "collected": {"iteration": it, "info": collected}, **algorithm.state()},
                        algorithm.buffers(), collected=True)
                    folder.update_info(segment={"collected_iteration": it})
                break
        except NumericalError as err:
            raise NumericalError(
                f"{cfg.name}, iteration {it}: {err}. The run stopped; its folder keeps the checkpoint "
                f"of the last complete iteration. {algorithm.advice(cfg)}") from err
        row.update(iteration=it, env_steps=algorithm.env_steps, iter_seconds=earlier + iter_clock.total,
                   wall_seconds=clock.total)
        rows.append(row)
        # checkpoint first (the resume point), then the human-readable logs
        folder.end_iteration(
            {"iteration": it, "env_steps": algorithm.env_steps, "wall_seconds": clock.total,
             "rows": rows, "losses": algorithm.losses, **algorithm.state()},
            algorithm.buffers(), rows, algorithm.losses,
        )
        if folder.plots:
            save_run_plots(folder.root)
        outer.set_postfix(eval_return=f"{row['eval_return']:.1f}")
        if not cfg.progress and folder.log:
            print(f"[{cfg.name}] iter {it}: {algorithm.summary(row)}")
    return rows


__all__ = ["Algorithm", "run_iterations"]
