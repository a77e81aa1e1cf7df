"""One entry point for every experiment: config + seed -> run folder.

Example (the smallest shipped experiment, a few minutes on 2 CPU cores):
    >>> from mbrl_lib.experiments import load_config, run_experiment
    >>> rows = run_experiment(load_config("halfcheetah_0_iter"), "runs/cheetah0")  # doctest: +SKIP

A run can be given a time budget (``hours``): it then stops at the last iteration boundary
that fits (an MPC run also between an iteration's data collection and its training), with a
complete checkpoint, and ``mbrl run --resume <folder>`` continues it, on this
machine or on another one from a committed copy of the folder. The estimates come from finished
iterations, rescaled to this machine where another made them; an MPC run's iteration 0, before
anything is finished, is estimated from one planning step timed here
(:mod:`mbrl_lib.experiments.pace`; ``mbrl reproduce`` also asks another seed's). A run that does
not plan (SAC, MBPO) always runs its iteration 0.
"""

from __future__ import annotations

import sys
from pathlib import Path

import torch
import yaml

from mbrl_lib import clock
from mbrl_lib.algorithms import build_algorithm
from mbrl_lib.configs import ConfigError, ExperimentConfig, make_config, save_config
from mbrl_lib.errors import NumericalError
from mbrl_lib.experiments import run_lock
from mbrl_lib.experiments.budget import Budget
from mbrl_lib.experiments.git_provenance import code_version
from mbrl_lib.experiments.preflight import check_env_id, check_planning_dtype, resolve_device
from mbrl_lib.experiments.run_folder import RunFolder, config_digest, is_storage_error
from mbrl_lib.experiments.skeleton import run_iterations

KEEPS_ITS_CONFIG = "a run keeps its config to the end: start a new run in a fresh folder"


def default_out_dir(cfg: ExperimentConfig) -> Path:
    return Path("runs") / cfg.name / f"seed{cfg.seed}"


def run_experiment(
    cfg: ExperimentConfig, out: str | Path | None = None, resume: bool = False,
    command: str | None = None, hours: float | None = None, discard_checkpoint_when_done: bool = False,
    plots: bool = True, log: bool = True, behaviour: dict | None = None,
) -> list[dict]:
    """Run ``cfg`` into the folder ``out`` (default ``runs/<name>/seed<seed>``); returns metrics rows.

    With ``resume`` the run continues after the last checkpointed iteration of ``out``; the
    config stored there is used, and a different ``cfg`` is refused (resuming must not change
    the experiment half-way). ``command`` is recorded in run_info.json (the CLI passes its
    own command line; by default the Python process's). ``hours``: stop at the last iteration
    boundary that fits this budget (fewer rows than ``num_iters`` are returned then).
    ``discard_checkpoint_when_done``: remove the checkpoints once the last iteration is done
    (``mbrl reproduce`` does, so that finished runs in results/ carry logs only).
    ``plots=False``: leave out the PNGs of ``plots/``, redrawn after every iteration otherwise
    (about a second each time: most of a small run's time in a notebook that draws its own).
    ``log=False``: print nothing per iteration (with ``progress: false`` a run prints one line
    per iteration; warnings and errors are raised or printed as always).
    ``behaviour``: the fingerprint of the code that runs (:func:`fingerprint.measure_config
    <mbrl_lib.experiments.fingerprint.measure_config>`), recorded in this segment of
    run_info.json, so that the report can tell later whether the code still behaves as it did
    for this run (``mbrl run`` and ``mbrl reproduce`` measure it; ``MBRL_FINGERPRINT=0`` turns
    that off).
    """
    if hours is not None and not (hours > 0 and hours < float("inf")):
        raise ConfigError(f"hours must be a positive number, got {hours!r}")
    cfg.validate()
    out = Path(out) if out is not None else default_out_dir(cfg)
    folder = RunFolder(out, plots=plots, log=log)
    if resume and not folder.config_path.exists():
        raise FileNotFoundError(f"--resume {out}: no config.yaml there; is it a run folder?")
    if not resume:                    # every check that can fail runs before the folder is made
        check_env_id(cfg.env_id)
        check_planning_dtype(cfg, resolve_device(cfg.device))
    clock.watch()                     # from here on, time the process spends stopped is not run time
    try:
        # one writer per folder: a second process fails here at once, naming this one
        with run_lock.hold(out):
            return _run_locked(cfg, folder, resume, command, hours, discard_checkpoint_when_done, behaviour)
    except KeyboardInterrupt as err:     # SIGINT, or SIGTERM under signals.graceful_stop
        err.run_folder = out
        raise
    except OSError as err:
        if is_storage_error(err):
            raise folder.storage_error(err) from None
        raise


def _resumed_config(cfg: ExperimentConfig, folder: RunFolder) -> ExperimentConfig:
    """The config stored in the folder, after checking that ``cfg`` asks for the same run."""
    out = folder.root
    stored_digest = folder.read_info().get("config_sha256")
    if stored_digest and stored_digest != config_digest(folder.config_path):
        raise ConfigError(
            f"--resume {out}: the config differs from the one the run started with (config.yaml "
            "was edited after the run started: its SHA-256 differs from the one in run_info.json); "
            f"{KEEPS_ITS_CONFIG}")
    stored = make_config(yaml.safe_load(folder.config_path.read_text()))
    from mbrl_lib.envs import task_revision

    made_on = folder.read_info().get("task_revision", 1)
    if made_on != task_revision(stored.env_id):
        raise ConfigError(
            f"--resume {out}: the run started on revision {made_on} of {stored.env_id}, and this "
            f"mbrl_lib defines revision {task_revision(stored.env_id)} (see mbrl_lib.envs.TASK_REVISIONS); "
            "a run cannot change its task half-way: start a new run in a fresh folder")
    differs = {k: (v, getattr(cfg, k)) for k, v in stored.to_dict().items()
               if getattr(cfg, k) != v and k not in ("progress", "num_threads", "device")}
    if differs:
        raise ConfigError(f"--resume {out}: the config differs from the one the run started with "
                          f"(in {differs}); {KEEPS_ITS_CONFIG}")
    stored.progress, stored.num_threads, stored.device = cfg.progress, cfg.num_threads, cfg.device
    return stored


def _run_locked(cfg: ExperimentConfig, folder: RunFolder, resume: bool, command: str | None,
                hours: float | None, discard_checkpoint_when_done: bool, behaviour: dict | None = None) -> list[dict]:
    """:func:`run_experiment` once the folder's lock is held."""
    out = folder.root
    if resume:
        cfg = _resumed_config(cfg, folder)
    # every check that can fail runs before any data is collected
    check_env_id(cfg.env_id)
    device = resolve_device(cfg.device)
    check_planning_dtype(cfg, device)
    folder.create(resume=resume)
    torch.set_num_threads(cfg.num_threads)
    if not resume:
        save_config(cfg, folder.config_path)
    checkpoint = folder.load_checkpoint() if resume else None
    if resume and checkpoint is None and folder.metrics_path.exists():
        from mbrl_lib.experiments.run_folder import read_metrics

        done = read_metrics(folder.metrics_path)
        if len(done) >= cfg.num_iters:
            print(f"{out}: all {cfg.num_iters} iterations are done already")
            return done
        raise FileNotFoundError(f"--resume {out}: metrics.csv has {len(done)} iterations but no "
                                "checkpoint is left to continue from; start a new run in a fresh folder")
    if resume and checkpoint is None:
        print(f"{out}: no checkpoint yet (the run stopped inside its first iteration): "
              "starting it from iteration 0", file=sys.stderr)
    code = code_version()     # of the code that runs now (uncommitted library edits: git_dirty)
    from mbrl_lib.envs import task_revision

    folder.start_segment(
        command or " ".join([Path(sys.argv[0]).name, *sys.argv[1:]]), code, str(device),
        config_digest(folder.config_path), 0 if checkpoint is None else checkpoint.iteration + 1, hours,
        task_revision=task_revision(cfg.env_id), behaviour=behaviour)
    if checkpoint is not None:
        folder.update_info(segment={"resumed_from_checkpoint": checkpoint.path.name})
    budget = Budget(hours)
    if hours is not None and cfg.algorithm == "mpc":
        # estimates from iterations another machine made are rescaled to this one (pace.py)
        from mbrl_lib.experiments.pace import PlanningPace, iteration_segment

        pace = PlanningPace(cfg)

        def rescale(rows: list[dict]) -> tuple[float, str]:
            return pace.factor(rows[-1], iteration_segment(folder.read_info(), int(rows[-1]["iteration"])))

        budget.rescale, budget.first_iteration = rescale, pace.first_iteration_seconds
    started = clock.now()
    stopped, rows, signal_name = "error", [], None
    try:
        algorithm = build_algorithm(cfg, device)     # the registry: config's algorithm -> class
        if resume:
            algorithm.inherit_run_info(folder.read_info())
        if info := algorithm.run_info():
            folder.update_info(**info)
        rows = run_iterations(cfg, folder, algorithm, checkpoint, budget)
        stopped = "finished" if len(rows) >= cfg.num_iters else "budget"
    except KeyboardInterrupt as err:     # Ctrl-C, or a signal under signals.graceful_stop
        stopped, signal_name = "signal", getattr(err, "name", "SIGINT")
        raise
    except NumericalError:
        stopped = "diverged"
        raise
    except OSError as err:
        stopped = "storage error" if is_storage_error(err) else "error"
        raise
    finally:
        folder.close()
        try:
            folder.end_segment(stopped, rows[-1]["wall_seconds"] if rows else None,
                               clock.now() - started, signal=signal_name)
        except OSError:
            if stopped != "storage error":   # the error on its way out already names the full disk
                raise
    if stopped == "budget":
        folder.keep_only_latest_checkpoint()
        where = (f"after iteration {len(rows) - 1} of {cfg.num_iters}" if rows
                 else f"before iteration 0 of {cfg.num_iters}")
        if budget.stopped_after_collection is not None:
            where = (f"inside iteration {budget.stopped_after_collection} of {cfg.num_iters}, after its data "
                     "collection (the resume trains and evaluates)")
        print(f"{out}: stopped {where}: {budget.reason}. "
              f"Continue with: mbrl run --resume {out} [--hours H]", file=sys.stderr)
    elif discard_checkpoint_when_done:
        folder.discard_checkpoints()
    return rows
