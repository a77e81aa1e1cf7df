"""Every full-scale experiment of the two assignments, as ``mbrl run`` invocations.

``mbrl reproduce`` runs them one after another into ``results/<experiment>/seed<N>/``: a run
that is missing starts, one that was interrupted resumes from its checkpoint, one that is
finished is skipped. ``--only PATTERN`` restricts to experiment names containing PATTERN;
``--dry-run`` prints the commands. Runs are sequential on purpose: two torch jobs side by side
on a small machine slow each other down far more than twice.

``--hours H`` is a budget for the whole queue: each run gets what is left of it and stops at
the last iteration boundary that fits, keeping one verified checkpoint in its folder. Commit
that folder and the next ``mbrl reproduce``, from any clone on any machine, continues it. A
run that finishes drops its checkpoints, so that results/ keeps only logs of finished runs.
"""

from __future__ import annotations

import fnmatch
import shlex
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path


@dataclass(frozen=True)
class Experiment:
    label: str
    """Folder name under results/: the config name, plus ``-key-value`` for a variant."""
    config: str
    overrides: tuple[str, ...] = field(default_factory=tuple)


def _variant(config: str, key: str, value) -> Experiment:
    return Experiment(f"{config}-{key}-{value}", config, (f"{key}={value}",))


EXPERIMENTS: list[Experiment] = [
    # Problem 1: the dynamics model alone, and two other settings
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
]


RESUMABLE_KEYS = ("num_threads", "device", "progress")
"""Config keys that may differ between the segments of one run (they do not change results)."""


def command(exp: Experiment, seed: int, results: Path) -> list[str]:
    out = results / exp.label / f"seed{seed}"
    args = ["mbrl", "run", exp.config, "--seed", str(seed), "--out", str(out), "--no-progress"]
    for o in exp.overrides:
        args += ["--set", o]
    return args


def status(out: Path, num_iters: int) -> str:
    """``missing``, ``partial`` (resumable) or ``done``."""
    from mbrl_lib.experiments.run_folder import RunFolder, read_metrics

    if not RunFolder(out).holds_run():
        return "missing"
    rows = read_metrics(out / "metrics.csv") if (out / "metrics.csv").exists() else []
    return "done" if len(rows) >= num_iters else "partial"


def reproduce(results: str | Path = "results", only: str | None = None, seeds=(1,), dry_run: bool = False,
              extra: tuple[str, ...] = (), hours: float | None = None) -> int:
    """Run (or resume, or skip) every chosen experiment and seed; returns an exit code.

    Each run is exactly what the printed ``mbrl run`` command would do (that command is what
    its run_info.json records). A run that fails raises after naming itself on stderr.
    """
    from mbrl_lib.experiments.config import ConfigError, load_config
    from mbrl_lib.experiments.runner import run_experiment

    results = Path(results)
    deadline = None if hours is None else time.monotonic() + hours * 3600
    chosen = [e for e in EXPERIMENTS if only is None or fnmatch.fnmatch(e.label, f"*{only}*")]
    if not chosen:
        raise ConfigError(f"--only {only!r} matches none of {[e.label for e in EXPERIMENTS]}")
    queue = [(exp, load_config(exp.config, list(exp.overrides) + list(extra)), seed)
             for exp in chosen for seed in seeds]
    resumable = [o for o in extra if o.split("=")[0] in RESUMABLE_KEYS]
    for n, (exp, cfg, seed) in enumerate(queue):
        out = results / exp.label / f"seed{seed}"
        state = status(out, cfg.num_iters)
        if state == "partial":   # only the settings a resume may change carry over
            args = ["mbrl", "run", "--resume", str(out), "--no-progress"] + sum((["--set", o] for o in resumable), [])
            run_cfg = load_config(out / "config.yaml", resumable + ["progress=false"])
        else:
            args = command(exp, seed, results) + sum((["--set", o] for o in extra), [])
            run_cfg = load_config(exp.config, list(exp.overrides) + list(extra) + ["progress=false"], seed=seed)
        print(f"[{state:7s}] {shlex.join(args)}", flush=True)
        if dry_run or state == "done":
            continue
        args.append("--discard-checkpoint-when-done")
        left = None
        if deadline is not None:
            left = (deadline - time.monotonic()) / 3600
            if left <= 0:
                _left_over(queue[n:], results)
                return 0
            args += ["--hours", f"{left:.4f}"]
        try:
            run_experiment(run_cfg, out, resume=state == "partial", command=shlex.join(args), hours=left,
                           discard_checkpoint_when_done=True)
        except BaseException:
            print(f"reproduce: {exp.label} seed {seed} ({out}) did not finish; stopping the queue",
                  file=sys.stderr)
            raise
        if status(out, cfg.num_iters) != "done":     # the budget ran out inside this run
            _left_over(queue[n:], results)
            return 0
    return 0


def _left_over(queue, results: Path) -> None:
    """Say what the budget left undone and how to go on."""
    print("the time budget is spent; not finished:", file=sys.stderr)
    for exp, cfg, seed in queue:
        out = results / exp.label / f"seed{seed}"
        print(f"  {exp.label} seed {seed}: {status(out, cfg.num_iters)}", file=sys.stderr)
    print("commit the run folders (an unfinished one keeps its newest checkpoint) and run "
          "mbrl reproduce again to continue", file=sys.stderr)
