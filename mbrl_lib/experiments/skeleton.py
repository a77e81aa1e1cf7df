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

An algorithm (:class:`~mbrl_lib.algorithms.base.Algorithm`) owns its models, buffers and the per-step model losses; the
skeleton owns the metrics rows, the clock and everything written to the run folder. A
:class:`~mbrl_lib.errors.NumericalError` inside an iteration stops the run with the iteration
and the algorithm's advice added; the folder keeps the checkpoint of the last complete one.
"""

from __future__ import annotations

from typing import Any

from tqdm.auto import tqdm

from mbrl_lib.algorithms.base import Algorithm
from mbrl_lib.clock import Stopwatch
from mbrl_lib.configs import ExperimentConfig
from mbrl_lib.errors import NumericalError
from mbrl_lib.experiments.budget import Budget
from mbrl_lib.experiments.plots import save_run_plots
from mbrl_lib.experiments.run_folder import Checkpoint, RunFolder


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


__all__ = ["run_iterations"]
