"""The results table: committed full-scale runs beside the numbers the assignments expect, as
markdown (``mbrl report``); with ``details``, the unfinished runs, the provenance of every run
and the per-iteration statistics of the MPC runs. Every verdict is computed from the run
folders (:mod:`~mbrl_lib.campaign.summaries`) against the assignments' expectations
(:mod:`~mbrl_lib.campaign.expectations`), never typed in.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable
from pathlib import Path

import yaml

from mbrl_lib.campaign.book_text import dropdown_markdown
from mbrl_lib.campaign.expectations import ASKED_WITHOUT_A_NUMBER
from mbrl_lib.campaign.provenance import provenance_table
from mbrl_lib.campaign.summaries import (
    iteration_statistics,
    mean_spread,
    run_dirs,
    run_progress,
    summarize,
    unfinished_runs,
)
from mbrl_lib.experiments import run_lock
from mbrl_lib.experiments.run_folder import read_metrics


def iteration_statistics_table(run: str | Path, rows: list[dict[str, float]] | None = None) -> str:
    """:func:`iteration_statistics` as a markdown table (``rows``: those statistics, if already read)."""
    def cell(v: float) -> str:
        return "n/a" if math.isnan(v) else f"{v:.1f}"

    lines = ["| iteration | env steps | average | std | min | max |", "| --- | --- | --- | --- | --- | --- |"]
    lines += [f"| {r['iteration']} | {r['env_steps']} | {cell(r['average'])} | {cell(r['std'])} | "
              f"{cell(r['min'])} | {cell(r['max'])} |" for r in (rows if rows is not None else iteration_statistics(run))]
    return "\n".join(lines) + "\n"


def unfinished_table(results: str | Path = "results") -> str:
    """A markdown list of the runs that have not finished (empty string if there are none)."""
    items = []
    for run, done, wanted in unfinished_runs(results):
        who = run_lock.holder(run)          # read without waiting: the writers replace files whole
        if who is not None:
            items.append(f"- {run.parent.name}/{run.name}: {done} of {wanted} iterations (under way now, "
                         f"{run_lock.describe(who)})")
            continue
        ckpts = sorted((run / "checkpoints").glob("[0-9]*")) if (run / "checkpoints").exists() else []
        resume = f"resumes from checkpoint {ckpts[-1].name}" if ckpts else "no checkpoint"
        items.append(f"- {run.parent.name}/{run.name}: {done} of {wanted} iterations ({resume}; "
                     "`mbrl reproduce` continues it)")
    return "\n".join(items) + ("\n" if items else "")


def _experiment_one_row(results: str | Path) -> str | None:
    """Iteration 0 of halfcheetah_multi_iter (MPC with a model of random data alone, the second
    assignment's cheetah) in a row of its own, from every run that has finished that iteration
    (a run still going on has its iteration 0 complete too); the first assignment's own version
    of it is halfcheetah_2017_random."""
    runs = [p.parent for p in sorted(Path(results).glob("halfcheetah_multi_iter/seed*/metrics.csv"))
            if read_metrics(p)]
    if not runs:
        return None
    firsts = [read_metrics(r / "metrics.csv")[0] for r in runs]
    seeds = [int(yaml.safe_load((r / "config.yaml").read_text())["seed"]) for r in runs]
    return (f"| halfcheetah_multi_iter, iteration 0 (random data only) | "
            f" | {mean_spread([f['eval_return'] for f in firsts])} | | "
            f"{', '.join(map(str, seeds))} | {int(firsts[0]['env_steps'])} | | (no target) |")


def _final_text(s) -> str:
    """The final result of an experiment as the report writes it: mean ± sd of the final
    returns, or the model's loss at step 500 where that is what is judged."""
    model_only = all(math.isnan(v) for v in s.final) and s.loss_at_500
    if model_only or (s.expectation and s.expectation.metric == "loss_at_500"):
        return "loss at step 500: " + ", ".join(f"{v:.3f}" for v in s.loss_at_500)
    return mean_spread(s.final)


def compact_report(results: str | Path = "results") -> str:
    """The report's table cut to three columns that a phone's width holds: the experiment, its
    final result and the verdict (:func:`write_report` has every column)."""
    summaries = summarize(results)
    if not summaries:
        return f"No runs under {results}/ yet."
    lines = ["| experiment | final (mean ± sd over seeds) | verdict |", "| --- | --- | --- |"]
    lines += [f"| {s.label} | {_final_text(s)} | {s.verdict} |" for s in summaries]
    return "\n".join(lines)


def write_report(results: str | Path = "results", details: bool = False) -> str:
    """A markdown table of every finished experiment under ``results``.

    ``details`` adds the unfinished runs, the provenance of every run (commits, machines, what
    changed since) and the per-iteration evaluation statistics of every MPC experiment.
    """
    summaries = summarize(results)
    if not summaries and _experiment_one_row(results) is None:
        return f"No runs under {results}/ yet (expected {results}/<experiment>/seed<N>/metrics.csv)."
    lines = [
        "| experiment | the assignment expects | final return (mean ± sd over seeds) | best evaluation (mean ± sd over seeds) "
        "| seeds | env steps | wall time | verdict |",
        "| --- | --- | --- | --- | --- | --- | --- | --- |",
    ]
    for s in summaries:
        expected = s.expectation.text if s.expectation else ASKED_WITHOUT_A_NUMBER.get(s.experiment, "")
        final = _final_text(s)
        lines.append(
            f"| {s.label} | {expected} | {final} | {mean_spread(s.best)} | "
            f"{', '.join(map(str, s.seeds))} | {s.env_steps_text} | {s.wall_text} | {s.verdict} |"
        )
        if s.experiment == "halfcheetah_multi_iter" and (row := _experiment_one_row(results)):
            lines.append(row)
    if not any(s.experiment == "halfcheetah_multi_iter" for s in summaries) and (
            row := _experiment_one_row(results)):
        lines.append(row)
    caveats = [(s.experiment, s.expectation.caveat) for s in summaries
               if s.expectation and s.expectation.caveat]
    for experiment, caveat in caveats:
        lines += ["", f"*not comparable* ({experiment}): {caveat}."]
    if any(s.previous_task for s in summaries):
        lines += ["", "*previous task definition*: made before the task became the assignment's "
                  "(mbrl_lib.envs.TASK_REVISIONS: the obstacle field's start region, the 7-DOF "
                  "reacher's arm and target); kept until re-run, and not judged against the "
                  "assignment's number."]
    if any("(bf16 planning)" in s.label for s in summaries):
        lines += ["", "*bf16 planning*: the MPC planner ran its model forwards in bfloat16 "
                  "(`--set planning_dtype=bfloat16`). On obstacles_1_iter "
                  "and halfcheetah_1_iter, same seeds in float32 and bfloat16 are both in the "
                  "table: compare those rows for the effect on the returns."]
    if any("(int8 planning)" in s.label for s in summaries):
        lines += ["", "*int8 planning*: the MPC planner ran the model's hidden layers with int8 "
                  "weights and dynamically quantized activations (`--set planning_dtype=int8`, or "
                  "`auto` where it measured fastest). On obstacles_1_iter and halfcheetah_1_iter, "
                  "same seeds in float32 and int8 are both in the table."]
    infos = [json.loads((r / "run_info.json").read_text()) for r in run_dirs(results) if (r / "run_info.json").exists()]
    # The model name alone does not tell machines apart (bf16 speed differs 5x between two
    # "Intel(R) Xeon(R) Processor"s); runs recorded before cpu_features existed say so.
    cpus = sorted({f"{i.get('cpu', '?')} [" + (" ".join(i["cpu_features"]) if "cpu_features" in i
                                              else "features not recorded") + "]" for i in infos})
    lines += ["", f"Measured on: {'; '.join(cpus)} (torch threads: "
              f"{', '.join(sorted({str(i.get('torch_threads')) for i in infos}))}). Wall times "
              "are comparable only between runs on the same machine."]
    if details:
        unfinished = unfinished_table(results)
        lines += ["", "## Unfinished runs", "", unfinished or "None."]
        lines += ["", "## Provenance", "", provenance_table(results)]
        lines += ["", "## Returns per iteration (MPC runs)"]
        statistics = {}  # MPC run -> its per-iteration statistics of the returns it reports
        for run in run_dirs(results):
            cfg = yaml.safe_load((run / "config.yaml").read_text())
            if cfg.get("algorithm", "mpc") == "mpc" and (cfg.get("num_eval_trajectories") or int(cfg.get("num_iters", 1)) > 1):
                statistics[run] = iteration_statistics(run)
        # Which runs predate the min/max columns of metrics.csv: named, so that an n/a is not
        # read as a failed evaluation.
        without_extremes = [f"{run.parent.name}/{run.name}" for run, rows in statistics.items()
                            if any(math.isnan(r["min"]) for r in rows)]
        lines += ["", "Per iteration, the average, standard deviation, minimum and maximum of the returns "
                  "of the evaluation episodes (metrics.csv: eval_return, eval_return_std, "
                  "eval_return_min, eval_return_max); for runs without evaluation episodes (the first "
                  "assignment's), of the paths the iteration collected (train_return and its _std, _min, "
                  "_max), as the first assignment's log prints them."]
        if without_extremes:
            lines[-1] += (" *n/a*: the run was made before metrics.csv recorded the minimum and maximum "
                          f"({', '.join(without_extremes)}); making it again fills them in.")
        for run, rows in statistics.items():
            lines += ["", f"### {run.parent.name}/{run.name}", "", iteration_statistics_table(run, rows)]
    return "\n".join(lines) + "\n"


def commands_dropdown(runs: Iterable[tuple[str, str | Path]], title: str = "The commands that made these runs") -> str:
    """Markdown for a chapter: a collapsed dropdown listing, per ``(label, run folder)``, how far
    the run got and the command that made it (with the number of resumes), in a code block whose
    long lines scroll inside the dropdown instead of widening the page. Empty when ``runs`` is."""
    lines = []
    for label, run in runs:
        run = Path(run)
        info = json.loads((run / "run_info.json").read_text()) if (run / "run_info.json").exists() else {}
        done, planned = run_progress(run)
        state = "finished" if planned and done >= planned else f"{done} of {planned} iterations so far"
        resumes = len(info.get("commands", [])) - 1
        state += f", resumed {resumes} time{'s' if resumes != 1 else ''}" if resumes > 0 else ""
        lines += [f"# {label} ({state})", info.get("command", "(no run_info.json: the command was not recorded)")]
    if not lines:
        return ""
    return dropdown_markdown(title, "\n".join(lines))


__all__ = ["commands_dropdown", "compact_report", "iteration_statistics_table", "unfinished_table", "write_report"]
