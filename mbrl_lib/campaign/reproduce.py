"""Every full-scale experiment of the two assignments, as ``mbrl run`` invocations.

``mbrl reproduce`` runs them one after another into ``results/<experiment>/seed<N>/``: a run
that is missing starts, one that was interrupted resumes from its checkpoint, one that is
finished is skipped. ``--only PATTERN`` restricts to experiment names containing PATTERN;
``--exact`` makes it the one experiment of that name (``--only halfcheetah_cem --exact``
leaves out ``halfcheetah_cem-cem_num_iters-2``). ``--dry-run`` prints the commands, each with
what its earlier iterations or other seeds took where the results folder holds a measurement.
Runs are sequential on purpose: two torch jobs side by side on a small machine slow each other
down far more than twice.

``--beyond`` takes the queue of :data:`BEYOND_ASSIGNMENTS` instead: the experiments of the book
that go past the assignments (iCEM, MPPI, PETS-style planning on the cheetah; the hopper; the
one-iteration runs of :data:`PETS_DIAGNOSIS`).

``--engine ray`` sends the queue to a Ray cluster, one task per run (see
:mod:`mbrl_lib.campaign.sweep`). ``--hours H`` is a budget for the whole queue: each run gets what is left of it and stops at
the last iteration boundary that fits (an MPC run possibly after an iteration's data collection),
keeping one verified checkpoint in its folder; a missing run is not started when another seed
of it took longer over its iteration 0 than the budget leaves (its time rescaled to this machine
where another made it) or, with no seed measured, when one evaluation step timed here says so
(:mod:`mbrl_lib.experiments.pace`). Commit
that folder and the next ``mbrl reproduce``, from any clone on any machine, continues it. A
run that finishes drops its checkpoints, so that results/ keeps only logs of finished runs.
"""

from __future__ import annotations

import fnmatch
import shlex
import sys
from dataclasses import dataclass, field
from pathlib import Path

from mbrl_lib import clock
from mbrl_lib.campaign.sweep import (
    RESUMABLE_KEYS,
    RunSpec,
    load_spec_config,
    run_spec,
    run_sweep,
    status,
    summary_table,
)


@dataclass(frozen=True)
class Experiment:
    label: str
    """Folder name under results/: the config name, plus ``-key-value`` for a variant."""
    config: str
    overrides: tuple[str, ...] = field(default_factory=tuple)


def _variant(config: str, key: str, value) -> Experiment:
    return Experiment(f"{config}-{key}-{value}", config, (f"{key}={value}",))


EXPERIMENTS: list[Experiment] = [
    # The first assignment (2017), on its own cheetah: experiment 1 (the model of the random
    # data alone, then MPC) and experiment 2 (15 iterations of on-policy aggregation)
    Experiment("halfcheetah_2017_random", "halfcheetah_2017_random"),
    Experiment("halfcheetah_2017_onpolicy", "halfcheetah_2017_onpolicy"),
    # The second assignment. Problem 1: the dynamics model alone, and two other settings
    Experiment("halfcheetah_0_iter", "halfcheetah_0_iter"),
    _variant("halfcheetah_0_iter", "num_layers", 10),
    _variant("halfcheetah_0_iter", "learning_rate", 0.01),
    # Problems 2 and 3
    Experiment("obstacles_1_iter", "obstacles_1_iter"),
    Experiment("obstacles_multi_iter", "obstacles_multi_iter"),
    Experiment("reacher_multi_iter", "reacher_multi_iter"),
    Experiment("halfcheetah_multi_iter", "halfcheetah_multi_iter"),
    # Problem 4: one value below and one above each default
    Experiment("reacher_ablation", "reacher_ablation"),
    _variant("reacher_ablation", "ensemble_size", 1),
    _variant("reacher_ablation", "ensemble_size", 10),
    _variant("reacher_ablation", "mpc_num_action_sequences", 500),
    _variant("reacher_ablation", "mpc_num_action_sequences", 2000),
    _variant("reacher_ablation", "mpc_horizon", 5),
    _variant("reacher_ablation", "mpc_horizon", 15),
    # Problem 5
    Experiment("halfcheetah_cem", "halfcheetah_cem"),
    _variant("halfcheetah_cem", "cem_num_iters", 2),
    # Problem 6: SAC, Dyna-style, MBPO
    Experiment("halfcheetah_mbpo-k0", "halfcheetah_mbpo", ("mbpo_rollout_length=0",)),
    Experiment("halfcheetah_mbpo-k1", "halfcheetah_mbpo", ("mbpo_rollout_length=1",)),
    Experiment("halfcheetah_mbpo-k10", "halfcheetah_mbpo", ("mbpo_rollout_length=10",)),
    # Does bf16 planning change the returns? Same seeds, same data and model, planning in
    # float32 vs bfloat16 (the planning issue's question), on obstacles and on the cheetah
    # (one iteration: random data, one model, MPC evaluation).
    _variant("obstacles_1_iter", "planning_dtype", "bfloat16"),
    Experiment("halfcheetah_1_iter", "halfcheetah_multi_iter", ("num_iters=1",)),
    Experiment("halfcheetah_1_iter-planning_dtype-bfloat16", "halfcheetah_multi_iter",
               ("num_iters=1", "planning_dtype=bfloat16")),
    # The same question for int8 hidden layers (planning_dtype int8), the faster dtype of
    # CPUs without native bf16.
    _variant("obstacles_1_iter", "planning_dtype", "int8"),
    Experiment("halfcheetah_1_iter-planning_dtype-int8", "halfcheetah_multi_iter",
               ("num_iters=1", "planning_dtype=int8")),
]


# Past the assignments, on the cheetah at the halfcheetah_cem budget (5 iterations of 5,000
# steps, the same model). Candidates per decision (ICEM.evaluations_per_decision): CEM-4 4,000;
# iCEM with N = 1350 3,998 (the CEM-4 budget) and with N = 333 995 (a quarter of it); MPPI
# 1000 x 4 updates = 4,000. PETS-style: a 5-member Gaussian ensemble with TS-inf propagation,
# 200 sequences x 5 particles x 4 iterations of CEM = the CEM-4 budget of model evaluations.
# Why PETS-style planning is where it is at iteration 0 (same seed, so the same random data as
# halfcheetah_cem's and halfcheetah_pets' seed 1): change one thing at a time on the way from
# PETS to CEM-4, and evaluate after the first model only (3 episodes: the widest of these plans
# 5 members x 1,000 sequences x 4 CEM iterations, 1.7x CEM-4's compute per decision).
#   PETS -> members' means instead of sampled TS-inf particles (same 200 x 4 search, same model)
#        -> CEM-4's search (1,000 sequences, 5 elites) on the same Gaussian model
#   and CEM-4 with PETS's search (200 sequences, 20 elites) on CEM-4's deterministic model.
_ITERATION_0 = ("num_iters=1", "num_eval_trajectories=3")
_MEANS = ("propagation=expectation", "num_particles=1")
PETS_DIAGNOSIS: list[Experiment] = [
    Experiment("halfcheetah_pets-iter0-member_means", "halfcheetah_pets", _ITERATION_0 + _MEANS),
    Experiment("halfcheetah_pets-iter0-member_means-cem4_search", "halfcheetah_pets",
               _ITERATION_0 + _MEANS + ("mpc_num_action_sequences=1000", "cem_num_elites=5")),
    Experiment("halfcheetah_cem-iter0-pets_search", "halfcheetah_cem",
               _ITERATION_0 + ("mpc_num_action_sequences=200", "cem_num_elites=20")),
]

# The standard benchmark: MBPO as its paper runs it on gymnasium's HalfCheetah-v5 to 100,000 real
# steps, and the paper's model-free baseline, SAC with one update per step, for as many steps.
MBPO_PAPER: list[Experiment] = [
    Experiment("halfcheetah_v5_mbpo_paper", "halfcheetah_v5_mbpo_paper"),
    Experiment("halfcheetah_v5_sac", "halfcheetah_v5_sac"),
]

BEYOND_ASSIGNMENTS: list[Experiment] = [
    Experiment("halfcheetah_icem", "halfcheetah_icem"),
    _variant("halfcheetah_icem", "mpc_num_action_sequences", 333),
    Experiment("halfcheetah_mppi", "halfcheetah_mppi"),
    Experiment("halfcheetah_pets", "halfcheetah_pets"),
    # Another robot (the first assignment's bonus): Hopper-v5, MPC with CEM against SAC at the
    # same 25,000 environment steps.
    Experiment("hopper_cem", "hopper_cem"),
    Experiment("hopper_sac", "hopper_sac"),
    *PETS_DIAGNOSIS,
    *MBPO_PAPER,
]


def specs(results: str | Path = "results", only: str | None = None, seeds=(1,),
          extra: tuple[str, ...] = (), beyond: bool = False, exact: bool = False) -> list[RunSpec]:
    """The queue as :class:`~mbrl_lib.campaign.sweep.RunSpec` s, every config checked first.

    ``only``: experiments whose name contains it (a glob pattern), or, with ``exact``, the one
    experiment of that name. ``beyond``: the queue of :data:`BEYOND_ASSIGNMENTS` instead of the
    assignments' one.
    """
    from mbrl_lib.configs import ConfigError, load_config

    pool = BEYOND_ASSIGNMENTS if beyond else EXPERIMENTS
    if exact and only is None:
        raise ConfigError("--exact needs --only NAME: the experiment to run")
    chosen = [e for e in pool
              if only is None or (e.label == only if exact else fnmatch.fnmatch(e.label, f"*{only}*"))]
    if not chosen:
        hint = "" if beyond else " (the experiments past the assignments need --beyond)"
        what = "names" if exact else "matches"
        raise ConfigError(f"--only {only!r} {what} none of {[e.label for e in pool]}{hint}")
    resumable = tuple(o for o in extra if o.split("=")[0] in RESUMABLE_KEYS)
    queue = []
    for exp in chosen:
        load_config(exp.config, list(exp.overrides) + list(extra))     # a bad key stops here
        queue += [RunSpec(exp.label, exp.config, tuple(exp.overrides) + tuple(extra), int(seed), str(results),
                          resumable) for seed in seeds]
    return queue


def command(exp: Experiment, seed: int, results: Path) -> list[str]:
    """The ``mbrl run`` command that makes one run of the queue from scratch."""
    return RunSpec(exp.label, exp.config, tuple(exp.overrides), seed, str(results)).command()


def reproduce(results: str | Path = "results", only: str | None = None, seeds=(1,), dry_run: bool = False,
              extra: tuple[str, ...] = (), hours: float | None = None, engine: str = "local",
              address: str | None = None, cpus_per_run: int = 1, beyond: bool = False,
              exact: bool = False) -> int:
    """Run (or resume, or skip) every chosen experiment and seed; returns an exit code.

    Each run is exactly what the printed ``mbrl run`` command would do (that command is what
    its run_info.json records). Locally the queue runs one run after another and stops at a
    failure (naming the run); with ``engine="ray"`` every run is a Ray task
    (:mod:`mbrl_lib.campaign.sweep`), failures are reported and the others go on.
    """
    results = Path(results)
    if engine == "ray" and not any(o.startswith("num_threads=") for o in extra):
        extra = (*extra, f"num_threads={cpus_per_run}")    # one torch thread per CPU Ray gives a run
    queue = specs(results, only, seeds, extra, beyond, exact)
    deadline = None if hours is None else clock.now() + hours * 3600
    states = [status(spec.out, load_spec_config(spec).num_iters) for spec in queue]
    for n, spec in enumerate(queue):     # in queue order, each run's state and command
        if states[n] != "done" and (why := _cannot_run_here(load_spec_config(spec))):
            states[n] = "skipped"
            print(f"[skipped] {spec.label} seed {spec.seed}: {why}", flush=True)
            continue
        args = spec.resume_command() if states[n] == "partial" else spec.command()
        print(f"[{states[n]:7s}] {shlex.join(args)}{_pace(spec, states[n])}", flush=True)
    if dry_run:
        return 0
    if engine != "local":
        outcomes = run_sweep(queue, engine, address, cpus_per_run, hours)
        print(summary_table(outcomes))
        return 1 if any(o.state == "failed" for o in outcomes) else 0
    for n, (spec, state) in enumerate(zip(queue, states, strict=True)):
        if state in ("done", "skipped"):      # only the run that is running changes its state
            continue
        left = None
        if deadline is not None:
            left = (deadline - clock.now()) / 3600
            if left <= 0:
                _left_over(queue[n:])
                return 0
        try:
            outcome = run_spec(spec, left)
        except BaseException:
            print(f"reproduce: {spec.label} seed {spec.seed} ({spec.out}) did not finish; stopping the queue",
                  file=sys.stderr)
            raise
        if outcome.state == "locked":       # another queue makes this one now: take the next
            print(f"[locked ] {spec.label} seed {spec.seed}: {outcome.error}; taking the next run", flush=True)
            continue
        if outcome.state == "skipped":      # another queue finished it since the listing above
            continue
        if outcome.state != "finished":     # the budget ran out inside this run
            _left_over(queue[n:])
            return 0
    return 0


def _pace(spec: RunSpec, state: str) -> str:
    """A shell comment for the queue listing: what the rest of this run should take, from what
    the results folder measured (its own last iteration, or a finished seed of the same
    experiment), and where that was measured; empty when nothing was.
    """

    from mbrl_lib.campaign.summaries import made_on_previous_task, seed_runs
    from mbrl_lib.experiments.budget import estimate_collection_seconds, estimate_iteration_seconds
    from mbrl_lib.experiments.pace import PlanningPace, cpu_name, iteration_segment
    from mbrl_lib.experiments.run_folder import COLLECTED_SUFFIX, RunFolder, read_metrics

    def where(run: Path, whole: bool = False) -> str:
        """The machine of the run's last segment, or (``whole``) of every segment, in order."""
        info = RunFolder(run).read_info()
        segments = info.get("segments") or [info]

        def machine(seg: dict) -> str:
            threads = seg.get("torch_threads")
            # the numbers and flags beside the name: three "AMD EPYC"s differed up to 9x in
            # planning speed (family 23 model 1 and a later AVX2 one, AVX-512 ones)
            cpu = cpu_name(seg.get("cpu", "machine not recorded"), seg.get("cpu_family_model"))
            flags = f" [{' '.join(seg['cpu_features'])}]" if seg.get("cpu_features") else ""
            return f"{cpu}{flags}, {threads} thread{'s' if threads != 1 else ''}"
        return "; then ".join(dict.fromkeys(machine(seg) for seg in (segments if whole else segments[-1:])))

    def factor_here(run: Path, rows: list[dict]) -> float:
        """How much longer the work of ``run``'s last iteration takes here (pace.py; 1.0 where
        it was made here, or nothing tells)."""
        if not rows or cfg.algorithm != "mpc":
            return 1.0
        segment = iteration_segment(RunFolder(run).read_info(), int(rows[-1]["iteration"]))
        try:
            return PlanningPace(cfg).factor(rows[-1], segment)[0]
        except RuntimeError:                        # the probe could not plan here (a listing goes on)
            return 1.0

    try:
        cfg = load_spec_config(spec)
        if state == "done":
            if made_on_previous_task(spec.out):
                return (f"  # made on a previous definition of {cfg.env_id} (mbrl_lib.envs.TASK_REVISIONS): "
                        f"to remake it, remove its folder (git rm -r {spec.out}) and run again")
            return ""
        if state == "partial":
            rows = read_metrics(spec.out / "metrics.csv")
            left = cfg.num_iters - len(rows)
            seconds = left * estimate_iteration_seconds(cfg, rows)
            newest = RunFolder(spec.out).checkpoint_folders()[:1]
            collected = ""
            if newest and newest[0].name.endswith(COLLECTED_SUFFIX):   # stopped inside an iteration
                seconds -= estimate_collection_seconds(cfg, rows)
                collected = f" (iteration {len(rows)}'s data is collected)"
            text = (f"  # {left} of {cfg.num_iters} iterations left{collected}: about {seconds / 3600:.1f} h "
                    f"at the pace of its last ({where(spec.out)})")
            # made on another machine: what the same work should take here (pace.py)
            if (factor := factor_here(spec.out, rows)) != 1.0:
                text += f", about {seconds * factor / 3600:.1f} h here (one evaluation step timed here)"
            return text
        if state == "missing":
            for other in seed_runs(spec.root, spec.label):
                if other != spec.out and status(other, cfg.num_iters) == "done":
                    rows = read_metrics(other / "metrics.csv")
                    hours = float(rows[-1]["wall_seconds"]) / 3600
                    text = f"  # {other.name} took {hours:.1f} h ({where(other, whole=True)})"
                    # rescaled by its last iteration's machine (an approximation where the seed
                    # moved between machines)
                    if (factor := factor_here(other, rows)) != 1.0:
                        text += f", about {hours * factor:.1f} h here (one evaluation step timed here)"
                    return text
    except (OSError, ValueError, KeyError, IndexError):
        return ""                                   # a listing never fails on an odd folder
    return ""


def _cannot_run_here(cfg) -> str | None:
    """Why this machine would refuse a run of ``cfg`` (the runner's rule), or None."""
    from mbrl_lib.experiments.preflight import bf16_refusal

    return bf16_refusal(cfg, "cuda" if cfg.device.startswith("cuda") else "cpu")


def _left_over(queue: list[RunSpec]) -> None:
    """Say what the budget left undone and how to go on."""
    print("the time budget is spent; not finished:", file=sys.stderr)
    for spec in queue:
        print(f"  {spec.label} seed {spec.seed}: {status(spec.out, load_spec_config(spec).num_iters)}",
              file=sys.stderr)
    print("commit the run folders (an unfinished one keeps its newest checkpoint) and run "
          "mbrl reproduce again to continue", file=sys.stderr)
