"""The committed runs, read: which have finished, what each experiment reached over its seeds,
and the numbers the chapters glue into their prose.

``results/<experiment>/seed<N>/`` holds the small files of one run (config.yaml, metrics.csv,
model_loss.csv, run_info.json). ``<experiment>`` is the config name, with a suffix for a
variant made with ``--set`` (for example ``reacher_ablation-ensemble_size-1``).
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from mbrl_lib.campaign.expectations import Expectation, expectation_for
from mbrl_lib.experiments.run_folder import read_metrics


@dataclass
class ExperimentSummary:
    experiment: str
    seeds: list[int]
    final: list[float]
    best: list[float]
    env_steps: int
    wall_seconds: list[float]
    loss_at_500: list[float]
    expectation: Expectation | None
    planning_dtypes: tuple[str, ...] = ()
    """The MPC runs' ``planning_dtype`` values (empty for runs that do not plan)."""
    previous_task: bool = False
    """Some run was made on an older definition of its task (:data:`mbrl_lib.envs.TASK_REVISIONS`)."""
    env_steps_per_seed: tuple[int, ...] = ()
    """Every run's environment steps (``env_steps`` is the last run's; episodes that end early
    make them differ between seeds)."""
    cpus: tuple[str, ...] = ()
    """The machines the runs were made on (every segment's CPU model and flags, as in the
    provenance table), without repeats: a mean wall time over several mixes their speeds."""

    @property
    def wall_text(self) -> str:
        """The mean wall time over the seeds, saying when it mixes CPUs."""
        if not self.wall_seconds:
            return ""
        mixed = f" (runs on {len(self.cpus)} kinds of machine)" if len(self.cpus) > 1 else ""
        return f"{np.mean(self.wall_seconds) / 60:.1f} min{mixed}"

    @property
    def env_steps_text(self) -> str:
        """The environment steps, or their range where the seeds differ."""
        steps = self.env_steps_per_seed or (self.env_steps,)
        return f"{min(steps)}" if min(steps) == max(steps) else f"{min(steps)}-{max(steps)}"

    @property
    def label(self) -> str:
        """The experiment name, marked when its runs planned in bfloat16 without the name saying
        so, and when they ran on a previous definition of the task."""
        label = self.experiment
        for dtype, tag in (("bfloat16", "bf16"), ("int8", "int8")):
            if dtype in self.planning_dtypes and "planning_dtype" not in self.experiment:
                label += f" ({tag} planning)"
        if self.previous_task:
            label += " (previous task definition)"
        return label

    @property
    def verdict(self) -> str:
        e = self.expectation
        if e is None:
            return "(no target)"
        if e.caveat:
            return "not comparable"
        if self.previous_task:
            return "previous task"
        values = self.loss_at_500 if e.metric == "loss_at_500" else self.final
        if not values or any(math.isnan(v) for v in values):
            return "incomplete"
        value = float(np.mean(values))
        ok = value >= e.threshold if e.higher_is_better else value <= e.threshold
        if ok and e.upper is not None and value > e.upper:
            return "above the range"
        return "meets" if ok else "misses"


def mean_spread(values: list[float]) -> str:
    """``mean ± sd`` over the seeds (sample standard deviation, n - 1), or the one value."""
    values = [v for v in values if not math.isnan(v)]
    if not values:
        return "n/a"
    if len(values) == 1:
        return f"{values[0]:.1f}"
    return f"{np.mean(values):.1f} ± {np.std(values, ddof=1):.1f}"


def run_progress(run: str | Path) -> tuple[int, int]:
    """(iterations in metrics.csv, iterations the run's config asks for); the run has finished
    when the first reaches the second."""
    run = Path(run)
    cfg = yaml.safe_load((run / "config.yaml").read_text()) if (run / "config.yaml").exists() else {}
    rows = read_metrics(run / "metrics.csv") if (run / "metrics.csv").exists() else []
    return len(rows), int(cfg.get("num_iters", 0) or 0)


def seed_runs(results: str | Path, experiment: str) -> list[Path]:
    """Every run folder ``results/<experiment>/seed<N>`` that holds a metrics.csv, finished or
    not, in the order of N (seed10 after seed2).

    >>> seed_runs("/nonexistent", "halfcheetah_multi_iter")
    []
    """
    folder = Path(results) / experiment
    if not folder.is_dir():
        return []
    runs = [d for d in folder.glob("seed*") if d.name[4:].isdigit() and (d / "metrics.csv").is_file()]
    return sorted(runs, key=lambda d: int(d.name[4:]))


def run_dirs(results: str | Path) -> list[Path]:
    """Every finished run folder under ``results``: its metrics.csv has all the iterations its
    config.yaml asks for. A run still going on, or stopped by a time budget, is left out
    (:func:`unfinished_runs` lists those)."""
    out = []
    for p in sorted(Path(results).glob("*/seed*/metrics.csv")):
        done, wanted = run_progress(p.parent)
        if wanted and done >= wanted:
            out.append(p.parent)
    return out


def unfinished_runs(results: str | Path) -> list[tuple[Path, int, int]]:
    """(run folder, iterations done, iterations asked for) of every run that has not finished."""
    out = []
    for cfg_path in sorted(Path(results).glob("*/seed*/config.yaml")):
        done, wanted = run_progress(cfg_path.parent)
        if done < wanted:
            out.append((cfg_path.parent, done, wanted))
    return out


def every_run_finished(results: str | Path, experiments: Iterable[str], seeds: Iterable[int] = (1, 2, 3)) -> bool:
    """Whether nothing is left to run: every experiment (a folder name under ``results``) has a
    finished run of each seed, and no run folder there is unfinished. The book speaks of results
    still to come only while this is False.

    >>> every_run_finished("/nonexistent", ["halfcheetah_multi_iter"])
    False
    >>> every_run_finished("/nonexistent", [])
    True
    """
    if unfinished_runs(results):
        return False
    for experiment in experiments:
        finished = set()
        for run in seed_runs(results, experiment):
            done, wanted = run_progress(run)
            if wanted and done >= wanted:
                finished.add(run.name)
        if not {f"seed{seed}" for seed in seeds} <= finished:
            return False
    return True


def _loss_at(run: Path, step: int) -> float:
    path = run / "model_loss.csv"
    if not path.exists():
        return float("nan")
    with path.open() as f:
        for row in csv.DictReader(f):
            if int(row["step"]) == step:
                return float(row["loss"])
    return float("nan")


def _runs_by_experiment(results: str | Path) -> dict[str, list[Path]]:
    """Finished run folders grouped by experiment (the folder above ``seed<N>``)."""
    groups: dict[str, list[Path]] = {}
    for run in run_dirs(results):
        groups.setdefault(run.parent.name, []).append(run)
    return groups


def summarize(results: str | Path) -> list[ExperimentSummary]:
    out = []
    for experiment, runs in sorted(_runs_by_experiment(results).items()):
        cfg = yaml.safe_load((runs[0] / "config.yaml").read_text())
        finals, bests, walls, losses, seeds, steps, all_steps = [], [], [], [], [], 0, []
        dtypes: set[str] = set()
        cpus: dict[str, None] = {}
        previous = False
        for run in runs:
            rows = read_metrics(run / "metrics.csv")
            if not rows:
                continue
            returns = run_returns(rows, cfg)
            finals.append(returns[-1])
            bests.append(float(np.nanmax(returns)) if not all(math.isnan(x) for x in returns) else float("nan"))
            walls.append(rows[-1]["wall_seconds"])
            steps = int(rows[-1]["env_steps"])
            all_steps.append(steps)
            losses.append(_loss_at(run, 500))
            run_cfg = yaml.safe_load((run / "config.yaml").read_text())
            seeds.append(int(run_cfg["seed"]))
            if run_cfg.get("algorithm") == "mpc":
                dtypes |= _planning_dtypes(run, run_cfg)
            previous |= made_on_previous_task(run)
            if (run / "run_info.json").exists():
                info = json.loads((run / "run_info.json").read_text())
                cpus.update((machine_name(seg), None) for seg in info.get("segments") or [info])
        out.append(ExperimentSummary(experiment, seeds, finals, bests, steps, walls, losses,
                                     expectation_for(experiment, cfg), tuple(sorted(dtypes)), previous,
                                     tuple(all_steps), tuple(cpus)))
    return out


def run_returns(rows: list[dict[str, float]], cfg: dict) -> list[float]:
    """The return a run reports per iteration: its evaluation episodes' mean, or, for an MPC run
    of several iterations without evaluation episodes (the first assignment's, whose log
    reports the on-policy paths), the mean return of the episodes it collected."""
    on_policy = (cfg.get("algorithm", "mpc") == "mpc" and int(cfg.get("num_eval_trajectories", 0)) == 0
                 and int(cfg.get("num_iters", 1)) > 1)
    return [r.get("train_return", float("nan")) if on_policy else r["eval_return"] for r in rows]


def made_on_previous_task(run: str | Path) -> bool:
    """Whether the run's task has been redefined since it was made (run_info.json's
    ``task_revision``, 1 where it is not recorded, against today's :func:`task_revision`)."""
    from mbrl_lib.envs import task_revision

    run = Path(run)
    env_id = yaml.safe_load((run / "config.yaml").read_text()).get("env_id", "")
    info = json.loads((run / "run_info.json").read_text()) if (run / "run_info.json").exists() else {}
    return int(info.get("task_revision", 1)) < task_revision(env_id)


def eval_standard_errors(run: str | Path) -> np.ndarray:
    """(n_iterations,) standard error of each iteration's evaluation mean, s / sqrt(n).

    ``s`` is the sample standard deviation of the n episode returns (the n - 1 form); metrics.csv's
    ``eval_return_std`` is the population one (divided by n), so ``s / sqrt(n)`` is
    ``eval_return_std / sqrt(n - 1)``. n is ``num_eval_trajectories`` of the run's config.yaml;
    with fewer than two episodes the error is unknown (NaN).
    """
    run = Path(run)
    n = yaml.safe_load((run / "config.yaml").read_text())["num_eval_trajectories"]
    std = np.array([r.get("eval_return_std", float("nan")) for r in read_metrics(run / "metrics.csv")])
    return std / math.sqrt(n - 1) if n and n > 1 else np.full_like(std, float("nan"))


def cumulative_planning_gflop(run: str | Path) -> np.ndarray:
    """(n_iterations,) model GFLOP an MPC run's planner had spent by the end of each iteration.

    Every planned step costs ``planning.model_gflop_per_decision`` of run_info.json (what
    ``planning_cost`` counts: candidates x rollouts x horizon x FLOPs of one member step). Iteration
    k plans its collection (k > 0; iteration 0 collects random steps) and its evaluation:

        decisions_k = (env_steps_k - env_steps_{k-1}) [k > 0] + num_eval_trajectories * eval_ep_len_k

    (``eval_ep_len`` is the mean length of the evaluation episodes). The running sum over k, times
    the GFLOP per decision, is the planning compute behind the return the run logged at k.
    """
    run = Path(run)
    info = json.loads((run / "run_info.json").read_text())
    if "planning" not in info:
        raise ValueError(f"{run}: run_info.json has no 'planning' record (not an MPC run, or one made "
                         "before the planning cost was recorded)")
    gflop = float(info["planning"]["model_gflop_per_decision"])
    episodes = int(yaml.safe_load((run / "config.yaml").read_text())["num_eval_trajectories"])
    rows = read_metrics(run / "metrics.csv")
    steps = np.array([r["env_steps"] for r in rows], dtype=float)
    collected = np.diff(steps, prepend=steps[:1])  # 0 at iteration 0: its data are random
    evaluated = episodes * np.array([r["eval_ep_len"] for r in rows], dtype=float)
    return gflop * np.cumsum(collected + evaluated)


@dataclass(frozen=True)
class FinalEvaluation:
    """The last iteration's evaluation of one finished run, with where and how it ran."""

    seed: int
    eval_return: float
    """Mean return of the evaluation episodes."""
    episode_std: float
    """Standard deviation of the evaluation episodes' returns."""
    episodes: int
    """Number of evaluation episodes."""
    wall_seconds: float
    git_commit: str
    cpu_features: tuple[str, ...] | None
    """The CPU flags recorded in run_info.json (None for runs that predate that record)."""
    dynamics_loss: float = float("nan")
    """The last iteration's model training loss (equal in twins that trained the same model)."""

    @property
    def standard_error(self) -> float:
        """Standard error of ``eval_return``, s / sqrt(n) with the sample standard deviation s:
        ``episode_std`` (the population one, as metrics.csv stores it) / sqrt(episodes - 1)."""
        return self.episode_std / math.sqrt(self.episodes - 1) if self.episodes > 1 else float("nan")


def final_evaluations(results: str | Path, experiment: str) -> dict[int, FinalEvaluation]:
    """seed -> :class:`FinalEvaluation` of every finished run of ``results/<experiment>/``."""
    out: dict[int, FinalEvaluation] = {}
    for run in _runs_by_experiment(results).get(experiment, []):
        rows = read_metrics(run / "metrics.csv")
        if not rows:
            continue
        cfg = yaml.safe_load((run / "config.yaml").read_text())
        info = json.loads((run / "run_info.json").read_text())
        flags = info.get("cpu_features")
        seed = int(cfg["seed"])
        out[seed] = FinalEvaluation(
            seed=seed,
            eval_return=float(rows[-1]["eval_return"]),
            episode_std=float(rows[-1].get("eval_return_std", float("nan"))),
            episodes=int(cfg.get("num_eval_trajectories") or 0),
            wall_seconds=float(rows[-1]["wall_seconds"]),
            git_commit=str(info.get("git_commit", "")),
            cpu_features=None if flags is None else tuple(flags),
            dynamics_loss=float(rows[-1].get("dynamics_loss", float("nan"))),
        )
    return dict(sorted(out.items()))


def _curve(runs: list[Path]) -> tuple[np.ndarray, np.ndarray]:
    """Per iteration: the mean over seeds of the evaluation return, and the mean episode std."""
    rows = [read_metrics(r / "metrics.csv") for r in runs]
    n = min(len(r) for r in rows)
    ret = np.array([[r[i]["eval_return"] for i in range(n)] for r in rows]).mean(axis=0)
    std = np.array([[r[i].get("eval_return_std", float("nan")) for i in range(n)] for r in rows]).mean(axis=0)
    return ret, std


def _change_and_error(runs: list[Path]) -> tuple[float, float]:
    """The change of the evaluation return from iteration 0 to the last (mean over seeds) and its
    standard error: over several seeds, the sample sd of the per-seed changes / sqrt(seeds); for
    one seed, that of the difference of its first and last evaluation means (episodes
    independent). NaN where it cannot be told."""
    changes, errors = [], []
    for run in runs:
        rows = read_metrics(run / "metrics.csv")
        if len(rows) > 1:
            changes.append(rows[-1]["eval_return"] - rows[0]["eval_return"])
            se = eval_standard_errors(run)
            errors.append(float(np.hypot(se[0], se[-1])))
    if not changes:
        return float("nan"), float("nan")
    if len(changes) > 1:
        return float(np.mean(changes)), float(np.std(changes, ddof=1) / math.sqrt(len(changes)))
    return changes[0], errors[0]


@dataclass(frozen=True)
class CurveSummary:
    """How one experiment's mean curve over its seeds moved, for a computed table."""

    experiment: str
    seeds: tuple[int, ...]
    first_iteration: str
    """What its iteration 0 evaluates: MPC with one model of the random data, or SAC after its
    first round of updates."""
    start: float
    """The mean over seeds of the evaluation return at iteration 0."""
    final: float
    change: float
    """Final minus iteration 0, the mean over seeds."""
    change_error: float
    """The standard error of ``change`` (:func:`_change_and_error`)."""
    best_iteration: int
    """The iteration where the mean over seeds peaks (the "best iteration" of the glossary)."""
    best: float
    verdict: str


def curve_summaries(results: str | Path = "results") -> list[CurveSummary]:
    """Per finished experiment with more than one iteration of evaluations: where its mean curve
    started, ended and peaked, and the change against its noise. Experiments without evaluation
    returns (the model-only runs, the first assignment's) are left out."""
    groups = _runs_by_experiment(results)
    out = []
    for s in summarize(results):
        runs = groups[s.experiment]
        if any(math.isnan(v) for v in s.final) or (s.expectation and s.expectation.metric == "loss_at_500"):
            continue
        ret, _ = _curve(runs)
        if len(ret) < 2 or np.isnan(ret).all():
            continue
        cfg = yaml.safe_load((runs[0] / "config.yaml").read_text())
        first = ("MPC, model of random data" if cfg.get("algorithm") != "mbpo"
                 else "SAC, first round of updates")
        change, error = _change_and_error(runs)
        best = int(np.nanargmax(ret))
        out.append(CurveSummary(s.experiment, tuple(s.seeds), first, float(ret[0]), float(ret[-1]), change, error,
                                best, float(ret[best]), s.verdict))
    return out


def _planning_dtypes(run: Path, run_cfg: dict) -> set[str]:
    """The dtypes a run planned in: its config's, or for ``auto`` those run_info records.

    ``auto`` chooses again at every start, so a run continued on another machine can have
    planned in more than one; each segment records its own choice (runs older than that record
    only the newest, at the top level).
    """
    dtype = str(run_cfg.get("planning_dtype", "float32"))
    if dtype != "auto" or not (run / "run_info.json").exists():
        return {dtype}
    info = json.loads((run / "run_info.json").read_text())
    chosen = {s["planning_dtype"] for s in info.get("segments", []) if "planning_dtype" in s}
    return chosen or {info.get("planning", {}).get("dtype", dtype)}


def iteration_statistics(run: str | Path) -> list[dict[str, float]]:
    """Per iteration of an MPC run: the average, standard deviation, minimum and maximum of the
    returns it reports (what the first assignment's log prints): those of its evaluation
    episodes, or, for a run without them (the first assignment's), those of the paths it
    collected (:func:`run_returns`); NaN where a run predates the std/min/max columns."""
    run = Path(run)
    rows = read_metrics(run / "metrics.csv")
    cfg = yaml.safe_load((run / "config.yaml").read_text()) if (run / "config.yaml").exists() else {}
    prefix = "eval_return" if int(cfg.get("num_eval_trajectories", 1) or 0) > 0 else "train_return"
    nan = float("nan")
    return [{"iteration": int(r["iteration"]), "env_steps": int(r["env_steps"]), "average": r.get(prefix, nan),
             "std": r.get(f"{prefix}_std", nan), "min": r.get(f"{prefix}_min", nan),
             "max": r.get(f"{prefix}_max", nan)} for r in rows]


def machine_name(segment: dict) -> str:
    """One run segment's CPU model and flags, e.g. ``AMD EPYC [avx2]``."""
    flags = " ".join(segment["cpu_features"]) if "cpu_features" in segment else "features not recorded"
    return f"{segment.get('cpu', '?')} [{flags}]"


__all__ = ["CurveSummary", "ExperimentSummary", "FinalEvaluation", "cumulative_planning_gflop", "curve_summaries",
           "eval_standard_errors",
           "final_evaluations", "iteration_statistics", "machine_name", "made_on_previous_task", "mean_spread",
           "run_dirs", "run_progress", "run_returns", "seed_runs", "summarize", "unfinished_runs"]
