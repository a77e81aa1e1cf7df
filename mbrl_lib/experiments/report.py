"""The results table: committed full-scale runs beside the numbers the assignments expect.

``results/<experiment>/seed<N>/`` holds the small files of one run (config.yaml, metrics.csv,
model_loss.csv, run_info.json). ``<experiment>`` is the config name, with a suffix for a
variant made with ``--set`` (for example ``reacher_ablation-ensemble_size-1``). The verdicts
below are computed from those files, never typed in.
"""

from __future__ import annotations

import csv
import itertools
import json
import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import yaml

from mbrl_lib.experiments import run_lock
from mbrl_lib.experiments.fingerprint import BehaviourCheck, behaviour_since, load_measured
from mbrl_lib.experiments.run_folder import read_metrics


@dataclass(frozen=True)
class Expectation:
    """What an assignment says a run should reach."""

    text: str
    """The expectation as the assignment words it."""
    metric: str
    """``eval_return`` (the final iteration's) or ``loss_at_500`` (training loss at step 500)."""
    threshold: float
    """The run meets the expectation when the metric is on the right side of this."""
    higher_is_better: bool = True
    upper: float | None = None
    """For an expected range ("about 250 to 350"): its other end. A run beyond it is reported as
    beyond the range, not as meeting it (the assignment's number is then not reproduced, even
    when ours is better)."""
    caveat: str = ""
    """Why our number cannot be set beside the assignment's (then the verdict says so)."""


EXPECTED = {
    "halfcheetah_0_iter": Expectation("loss < 0.2 by step 500", "loss_at_500", 0.2, higher_is_better=False),
    "obstacles_1_iter": Expectation("eval return > -70", "eval_return", -70.0),
    "obstacles_multi_iter": Expectation("about -25 to -20", "eval_return", -25.0, upper=-20.0),
    "reacher_multi_iter": Expectation("about -300 to -250", "eval_return", -300.0, upper=-250.0),
    "halfcheetah_multi_iter": Expectation("about 250 to 350", "eval_return", 250.0, upper=350.0),
    "halfcheetah_cem": Expectation("about 800 or more", "eval_return", 800.0),
    "halfcheetah_mbpo": Expectation("about 700 or more at rollout length 10", "eval_return", 700.0),
}
"""Keyed by experiment folder name; the MBPO expectation applies to rollout length 10 only."""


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


def _mean_spread(values: list[float]) -> str:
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


def _loss_at(run: Path, step: int) -> float:
    path = run / "model_loss.csv"
    if not path.exists():
        return float("nan")
    with path.open() as f:
        for row in csv.DictReader(f):
            if int(row["step"]) == step:
                return float(row["loss"])
    return float("nan")


def _expectation(experiment: str, cfg: dict) -> Expectation | None:
    if cfg.get("algorithm") == "mbpo":
        return EXPECTED["halfcheetah_mbpo"] if cfg.get("mbpo_rollout_length") == 10 else None
    if experiment.startswith("halfcheetah_cem-cem_num_iters-"):
        # "around 800 or higher when using CEM on the cheetah env. Try a cem_num_iters value of
        # both 2 and 4": the expectation covers both settings
        return EXPECTED["halfcheetah_cem"]
    return EXPECTED.get(experiment)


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
                cpus.update((_machine(seg), None) for seg in info.get("segments") or [info])
        out.append(ExperimentSummary(experiment, seeds, finals, bests, steps, walls, losses,
                                     _expectation(experiment, cfg), tuple(sorted(dtypes)), previous,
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


def _change_in_errors(runs: list[Path]) -> str:
    """How the change from iteration 0 to the last compares with its noise, as a clause.

    Several seeds: the change of each seed, and the standard error of their mean (sample sd /
    sqrt(seeds)). One seed: the change in standard errors of the difference of its first and
    last evaluation means (episodes independent). Empty when neither can be told.
    """
    changes, errors = [], []
    for run in runs:
        rows = read_metrics(run / "metrics.csv")
        if len(rows) > 1:
            changes.append(rows[-1]["eval_return"] - rows[0]["eval_return"])
            se = eval_standard_errors(run)
            errors.append(float(np.hypot(se[0], se[-1])))
    if len(changes) > 1:
        se_mean = float(np.std(changes, ddof=1) / math.sqrt(len(changes)))
        return (f" (per seed {', '.join(f'{c:+.1f}' for c in changes)}; standard error of their mean "
                f"{se_mean:.1f})")
    if len(changes) == 1 and math.isfinite(errors[0]) and errors[0] > 0:
        return f" ({abs(changes[0]) / errors[0]:.1f} standard errors of the two evaluations)"
    return ""


def _first_iteration(run: Path) -> str:
    """What a run's iteration 0 evaluates, from its config, as a parenthesis for :func:`describe`."""
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    if cfg.get("algorithm") != "mbpo":
        return "trained on the random data only"
    rollouts = " and model rollouts from it" if int(cfg.get("mbpo_rollout_length", 0)) > 0 else ""
    return f"SAC after its first round of updates, on the random data{rollouts}"


def describe(results: str | Path = "results") -> dict[str, str]:
    """A paragraph per experiment, computed from its runs: experiment name -> text.

    It states the final and best evaluation returns, how the curve moved from iteration 0 to the
    end and how that change compares with its noise (:func:`_change_in_errors`), and the verdict.
    Iteration 0 is named by what it is (:func:`_first_iteration`): for MPC one model trained on
    the random data only, for MBPO and SAC the actor after its first round of updates. Nothing in
    it is typed in.
    """
    groups = _runs_by_experiment(results)
    out: dict[str, str] = {}
    for s in summarize(results):
        runs = groups[s.experiment]
        seeds = f"seed{'s' if len(s.seeds) > 1 else ''} {', '.join(map(str, s.seeds))}"
        if s.expectation and s.expectation.metric == "loss_at_500" or all(math.isnan(v) for v in s.final):
            text = (f"Training loss at step 500: {', '.join(f'{v:.3f}' for v in s.loss_at_500)} "
                    f"({seeds}).")
        else:
            ret, _ = _curve(runs)  # the spread is judged per run (_change_in_errors)
            text = f"Final evaluation return {_mean_spread(s.final)} ({seeds}, {s.env_steps_text} env steps)"
            if len(ret) > 1:
                change = ret[-1] - ret[0]
                best_it = int(np.nanargmax(ret))
                text += (f"; from {ret[0]:.1f} at iteration 0 ({_first_iteration(runs[0])}) it "
                         f"{'rose' if change > 0 else 'fell'} by {abs(change):.1f}{_change_in_errors(runs)}, "
                         f"and {'the mean over seeds' if len(runs) > 1 else 'the curve'} peaked at "
                         f"iteration {best_it}, at {ret[best_it]:.1f}")
            text += "."
        e = s.expectation
        if e is None:
            text += " The assignment gives no number for it."
        elif s.verdict == "not comparable":
            text += f" The assignment expects {e.text}, but the returns are not on its scale."
        elif s.verdict == "previous task":
            text += (f" The assignment expects {e.text}, but these runs were made on the previous "
                     "definition of the task, so they are not judged against it until they are re-run.")
        else:
            text += f" The assignment expects {e.text}: **{s.verdict}**."
        if s.previous_task and s.verdict != "previous task":
            text += " Made on the previous definition of the task (kept until it is re-run)."
        if "bfloat16" in s.planning_dtypes:
            text += " Planned in bfloat16."
        if "int8" in s.planning_dtypes:
            text += " Planned with int8 hidden layers."
        out[s.experiment] = text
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


# The code an experiment's results depend on, for "changed since": the task's own module and
# the shared code of its loop (edits that cannot reach a result, such as comments and docstrings,
# are left out by run_folder.changed_since).
_SHARED_CODE = ("mbrl_lib/envs/tasks.py", "mbrl_lib/envs/_common.py", "mbrl_lib/data", "mbrl_lib/models",
                "mbrl_lib/experiments/common.py", "mbrl_lib/experiments/config.py")
_ALGORITHM_CODE = {"mpc": ("mbrl_lib/planning", "mbrl_lib/experiments/mpc_loop.py"),
                   "mbpo": ("mbrl_lib/agents", "mbrl_lib/experiments/mbpo_loop.py",
                            "mbrl_lib/experiments/mpc_loop.py")}
_TASK_CODE = {"mbrl_lib/Obstacles-v0": "mbrl_lib/envs/obstacles.py",
              "mbrl_lib/Reacher7DOF-v0": "mbrl_lib/envs/reacher7dof.py",
              "mbrl_lib/Reacher7DOFRandomTarget-v0": "mbrl_lib/envs/reacher7dof.py",
              "mbrl_lib/HalfCheetah-v0": "mbrl_lib/envs/half_cheetah.py",
              "mbrl_lib/HalfCheetah2017-v0": "mbrl_lib/envs/half_cheetah_2017.py"}


def _config_files(name: str) -> tuple[str, ...]:
    """The shipped YAML files a config of this name is made of: its own and those its ``base``
    chain loads; the whole configs folder when ``name`` is not a shipped config (a run of a
    YAML file elsewhere) or a file does not parse."""
    from mbrl_lib.experiments.config import CONFIG_DIR

    files: list[str] = []
    while name:
        path = CONFIG_DIR / f"{name}.yaml"
        if not path.exists() or f"mbrl_lib/configs/{path.name}" in files:
            return ("mbrl_lib/configs",)
        files.append(f"mbrl_lib/configs/{path.name}")
        try:
            name = (yaml.safe_load(path.read_text()) or {}).get("base")
        except yaml.YAMLError:
            return ("mbrl_lib/configs",)
    return tuple(files)


def code_paths(cfg: dict) -> tuple[str, ...]:
    """The repository paths whose changes can change the results of a run with config ``cfg``:
    its task's module, the shared code, its algorithm's, and the config files it was built from
    (a change to another experiment's YAML cannot change it)."""
    task = _TASK_CODE.get(cfg.get("env_id", ""), "mbrl_lib/envs")
    return (task, *_SHARED_CODE, *_ALGORITHM_CODE.get(cfg.get("algorithm", "mpc"), ()),
            *_config_files(str(cfg.get("name", ""))))


@dataclass(frozen=True)
class Provenance:
    """Where and with which code one run was made."""

    run: Path
    commits: tuple[str, ...]
    """Every segment's commit (one per invocation of ``mbrl run``), in order, without repeats."""
    dirty: bool
    """Some segment ran with uncommitted library changes."""
    machines: tuple[str, ...]
    changed_since: tuple[str, ...] | None
    """Files of :func:`code_paths` that differ between the run's last commit and this checkout
    (None: cannot be told here, e.g. no git or the commit is unknown)."""
    changed_between_segments: tuple[str, ...] | None
    """Files of :func:`code_paths` that differ between the commits of two consecutive segments:
    the run's later iterations were made with other code than its earlier ones (None: cannot be
    told here; empty for a run made at one commit)."""
    behaviour: BehaviourCheck | None = None
    """The run's fingerprint against its family's golden one here (None: not asked)."""


def _machine(segment: dict) -> str:
    """One run segment's CPU model and flags, e.g. ``AMD EPYC [avx2]``."""
    flags = " ".join(segment["cpu_features"]) if "cpu_features" in segment else "features not recorded"
    return f"{segment.get('cpu', '?')} [{flags}]"


def provenance(run: str | Path, measured_later: dict | None = None) -> Provenance:
    """Where and with which code ``run`` was made, and whether the code at hand still behaves as
    that code did (``measured_later``: ``results/fingerprints.json``, for runs that recorded no
    fingerprint; read from beside the run's experiment folder when not given)."""
    from mbrl_lib.experiments.run_folder import changed_since

    run = Path(run)
    if measured_later is None:
        measured_later = load_measured(run.parent.parent)
    info = json.loads((run / "run_info.json").read_text()) if (run / "run_info.json").exists() else {}
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    segments = info.get("segments") or [info]       # runs from before segments: one
    commits = tuple(dict.fromkeys(str(s.get("git_commit") or "?") for s in segments))
    machines = tuple(dict.fromkeys(_machine(s) for s in segments))
    paths = code_paths(cfg)
    last = commits[-1] if commits and commits[-1] != "?" else None
    changed = changed_since(last, paths)
    between: set[str] | None = set()
    for earlier, later in itertools.pairwise(commits):
        step = None if "?" in (earlier, later) else changed_since(earlier, paths, until=later)
        if step is None:
            between = None
            break
        between.update(step)
    return Provenance(run, commits, any(bool(s.get("git_dirty")) for s in segments), machines,
                      None if changed is None else tuple(changed),
                      None if between is None else tuple(sorted(between)),
                      behaviour_since(info, cfg, measured_later))


def _changed_files_text(files: tuple[str, ...] | None) -> str:
    if files is None:
        return "unknown here"
    if not files:
        return "no"
    shown = ", ".join(f.removeprefix("mbrl_lib/") for f in files[:4])
    more = f" and {len(files) - 4} more" if len(files) > 4 else ""
    return f"{len(files)} files: {shown}{more}"


def provenance_table(results: str | Path = "results") -> str:
    """A markdown table: per finished run, its commits, machines, and whether the code at hand
    behaves as the code that made it (its fingerprint against its family's golden one). Where that
    cannot be told (no fingerprint, or none of its machine here), the files of :func:`code_paths`
    that changed since stand in (and, for a run continued at another commit, those that changed
    between its segments)."""
    lines = ["| run | commit(s) | machine(s) | behaviour of the code now |", "| --- | --- | --- | --- |"]
    measured = load_measured(results)
    for run in run_dirs(results):
        p = provenance(run, measured or {})
        commits = ", ".join(c[:8] for c in p.commits) + (" (uncommitted changes)" if p.dirty else "")
        if p.behaviour is not None and p.behaviour.state != "unknown":
            across = " (continued on another machine)" if len(p.machines) > 1 else ""
            lines.append(f"| {run.parent.name}/{run.name} | {commits} | {'; '.join(p.machines)}{across} | "
                         f"{p.behaviour.text} |")
            continue
        why = p.behaviour.text if p.behaviour is not None else "no fingerprint"
        changed = f"unknown ({why}); files changed since: {_changed_files_text(p.changed_since)}"
        if p.changed_between_segments is None:
            changed += "; between its segments: unknown here"
        elif p.changed_between_segments:
            changed += f"; between its segments: {_changed_files_text(p.changed_between_segments)}"
        across = " (continued on another machine)" if len(p.machines) > 1 else ""
        lines.append(f"| {run.parent.name}/{run.name} | {commits} | {'; '.join(p.machines)}{across} | {changed} |")
    return "\n".join(lines) + "\n"


def iteration_statistics(run: str | Path) -> list[dict[str, float]]:
    """Per iteration of an MPC run: the average, standard deviation, minimum and maximum of its
    evaluation returns (what the first assignment's log prints); NaN where a run predates the
    min/max columns."""
    rows = read_metrics(Path(run) / "metrics.csv")
    nan = float("nan")
    return [{"iteration": int(r["iteration"]), "env_steps": int(r["env_steps"]), "average": r["eval_return"],
             "std": r.get("eval_return_std", nan), "min": r.get("eval_return_min", nan),
             "max": r.get("eval_return_max", nan)} for r in rows]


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
    """The first assignment's experiment 1 (a model of random data alone, with MPC, on the
    cheetah) is iteration 0 of halfcheetah_multi_iter: its own row, from every run that has
    finished that iteration (a run still going on has its iteration 0 complete too)."""
    runs = [p.parent for p in sorted(Path(results).glob("halfcheetah_multi_iter/seed*/metrics.csv"))
            if read_metrics(p)]
    if not runs:
        return None
    firsts = [read_metrics(r / "metrics.csv")[0] for r in runs]
    seeds = [int(yaml.safe_load((r / "config.yaml").read_text())["seed"]) for r in runs]
    return (f"| halfcheetah_multi_iter, iteration 0 (random data only; first assignment, experiment 1) | "
            f"report it (no number given) | {_mean_spread([f['eval_return'] for f in firsts])} | | "
            f"{', '.join(map(str, seeds))} | {int(firsts[0]['env_steps'])} | | (no target) |")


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
        expected = s.expectation.text if s.expectation else ""
        final = _mean_spread(s.final)
        model_only = all(math.isnan(v) for v in s.final) and s.loss_at_500
        if model_only or (s.expectation and s.expectation.metric == "loss_at_500"):
            final = "loss at step 500: " + ", ".join(f"{v:.3f}" for v in s.loss_at_500)
        lines.append(
            f"| {s.label} | {expected} | {final} | {_mean_spread(s.best)} | "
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
        lines += ["", "## Evaluation returns per iteration (MPC runs)"]
        statistics = {}  # MPC run -> its per-iteration evaluation statistics
        for run in run_dirs(results):
            cfg = yaml.safe_load((run / "config.yaml").read_text())
            if cfg.get("algorithm", "mpc") == "mpc" and cfg.get("num_eval_trajectories"):
                statistics[run] = iteration_statistics(run)
        # Which runs predate the min/max columns of metrics.csv: named, so that an n/a is not
        # read as a failed evaluation.
        without_extremes = [f"{run.parent.name}/{run.name}" for run, rows in statistics.items()
                            if any(math.isnan(r["min"]) for r in rows)]
        lines += ["", "Per iteration, the average, standard deviation, minimum and maximum of the returns "
                  "of the evaluation episodes (metrics.csv: eval_return, eval_return_std, "
                  "eval_return_min, eval_return_max)."]
        if without_extremes:
            lines[-1] += (" *n/a*: the run was made before metrics.csv recorded the minimum and maximum "
                          f"({', '.join(without_extremes)}); making it again fills them in.")
        for run, rows in statistics.items():
            lines += ["", f"### {run.parent.name}/{run.name}", "", iteration_statistics_table(run, rows)]
    return "\n".join(lines) + "\n"
