"""Sweeps: the cross product of seeds and grid values, one run folder each, run here or on Ray.

    mbrl sweep obstacles_1_iter --seeds 1 2 3 --grid mpc_horizon=5,10,15 --out sweeps/h
    mbrl sweep obstacles_1_iter --seeds 1 2 --grid mpc_horizon=5,10 --out /shared/h --engine ray

A run is the unit of work and its folder the unit of state, exactly as in ``mbrl reproduce``
(folders are named the same way: ``<config>[-key-value...]/seed<N>``). Submitting a sweep again
skips the finished runs and resumes the interrupted ones from their checkpoints; a run that
fails is reported with its folder and error and the others go on.

With ``engine="ray"`` every run is one Ray task that asks for ``cpus_per_run`` CPUs, so Ray
packs the runs onto the nodes of a cluster. The run folders must be on storage every node
sees: before anything is submitted, one probe task per node writes and removes a file there.
``ray`` is an optional dependency (``pip install 'mbrl_lib[ray]'``), imported only for it.
"""

from __future__ import annotations

import itertools
import shlex
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path

from mbrl_lib import clock
from mbrl_lib.configs import ConfigError

RESUMABLE_KEYS = ("num_threads", "device", "progress")
"""Config keys that may differ between the segments of one run (they do not change results)."""

RAY_MISSING = ("--engine ray needs Ray, which is an optional dependency: pip install 'mbrl_lib[ray]' "
               "(or pip install ray), or use --engine local")


@dataclass(frozen=True)
class RunSpec:
    """One run: a config with overrides and a seed, into ``<root>/<label>/seed<seed>``."""

    label: str
    """Folder name: the config name, plus ``-key-value`` for every grid or variant key."""
    config: str
    """A shipped config name or a YAML path."""
    overrides: tuple[str, ...]
    seed: int
    root: str
    """The folder that holds the experiments' folders (a string: it travels to Ray workers)."""
    resumable: tuple[str, ...] = field(default_factory=tuple)
    """Overrides that a resume carries over too (only keys of :data:`RESUMABLE_KEYS`)."""

    @property
    def out(self) -> Path:
        return Path(self.root) / self.label / f"seed{self.seed}"

    def command(self) -> list[str]:
        """The ``mbrl run`` command line that makes this run from scratch."""
        args = ["mbrl", "run", self.config, "--seed", str(self.seed), "--out", str(self.out), "--no-progress"]
        for o in self.overrides:
            args += ["--set", o]
        return args

    def resume_command(self) -> list[str]:
        return ["mbrl", "run", "--resume", str(self.out), "--no-progress"] + sum(
            (["--set", o] for o in self.resumable), [])


def status(out: Path, num_iters: int) -> str:
    """``missing``, ``partial`` (resumable) or ``done``."""
    from mbrl_lib.experiments.run_folder import RunFolder, read_metrics

    if not RunFolder(out).holds_run():
        return "missing"
    rows = read_metrics(out / "metrics.csv") if (out / "metrics.csv").exists() else []
    return "done" if len(rows) >= num_iters else "partial"


@dataclass
class Outcome:
    """What became of one run of a sweep."""

    spec: RunSpec
    state: str
    """``skipped`` (already done), ``finished``, ``stopped`` (time budget), ``locked`` (another
    process is making it now: left to that one) or ``failed``."""
    final_return: float = float("nan")
    seconds: float = 0.0
    error: str = ""


def load_spec_config(spec: RunSpec):
    from mbrl_lib.configs import load_config

    return load_config(spec.config, list(spec.overrides) + ["progress=false"], seed=spec.seed)


def run_spec(spec: RunSpec, hours: float | None = None) -> Outcome:
    """Start, resume or skip one run (in this process); what every engine runs per run. With
    ``hours``, a missing run that another seed says would not get through iteration 0 in time
    is not started (state ``stopped``)."""

    from mbrl_lib.experiments import run_lock

    cfg = load_spec_config(spec)
    if (who := run_lock.holder(spec.out)) is not None:     # another queue or task runs it now
        return Outcome(spec, "locked", error=f"under way in {run_lock.describe(who)}")
    state = status(spec.out, cfg.num_iters)
    if state == "done":
        return Outcome(spec, "skipped")
    if state == "missing" and hours is not None and (why := _first_iteration_too_long(spec, hours)):
        print(f"not starting {spec.label} seed {spec.seed}: {why}", file=sys.stderr)
        return Outcome(spec, "stopped")
    try:
        with run_lock.hold(spec.out):
            # looked at again under the lock: another queue may have made or moved it meanwhile
            state = status(spec.out, cfg.num_iters)
            if state == "done":
                return Outcome(spec, "skipped")
            return _run_held(spec, cfg, state, hours)
    except run_lock.RunLocked as err:
        return Outcome(spec, "locked", error=f"under way in {run_lock.describe(err.who)}")


def _run_held(spec: RunSpec, cfg, state: str, hours: float | None) -> Outcome:
    """:func:`run_spec` with the run folder's lock held."""
    from mbrl_lib.configs import load_config
    from mbrl_lib.experiments.fingerprint import fingerprint_wanted, measure_config
    from mbrl_lib.experiments.runner import run_experiment

    args = spec.resume_command() if state == "partial" else spec.command()
    args.append("--discard-checkpoint-when-done")
    if hours is not None:
        args += ["--hours", f"{hours:.4f}"]
    if state == "partial":
        cfg = load_config(spec.out / "config.yaml", list(spec.resumable) + ["progress=false"])
    started = clock.now()
    rows = run_experiment(cfg, spec.out, resume=state == "partial", command=shlex.join(args), hours=hours,
                          discard_checkpoint_when_done=True, behaviour=measure_config(cfg) if fingerprint_wanted() else None)
    final = float(rows[-1]["eval_return"]) if rows else float("nan")
    done = status(spec.out, cfg.num_iters) == "done"
    return Outcome(spec, "finished" if done else "stopped", final, clock.now() - started)


def _first_iteration_too_long(spec: RunSpec, hours: float) -> str:
    """Why a missing run should not start within ``hours``, or "": a run's own budget cannot
    stop inside its iteration 0, so the estimate is made here first, from another seed of the
    same experiment (the slowest, its time rescaled to this machine where another made it,
    see :mod:`~mbrl_lib.experiments.pace`) or, for an MPC run with no seed measured yet, from
    one evaluation step timed here; with the budget's margin."""
    from mbrl_lib.campaign.summaries import seed_runs
    from mbrl_lib.experiments.budget import SAFETY
    from mbrl_lib.experiments.pace import PlanningPace, iteration_segment
    from mbrl_lib.experiments.run_folder import RunFolder, read_metrics

    cfg = load_spec_config(spec)
    pace = PlanningPace(cfg)
    measured = []
    for other in seed_runs(spec.root, spec.label):
        try:
            rows = read_metrics(other / "metrics.csv")
            if other == spec.out or not rows:
                continue
            factor, basis = pace.factor(rows[0], iteration_segment(RunFolder(other).read_info(), 0))
            seconds = float(rows[0]["iter_seconds"]) * factor
            measured.append((seconds, f"took {seconds / 60:.1f} min on {other}{basis}" if factor == 1.0
                             else f"should take {seconds / 60:.1f} min here, from {other}{basis}"))
        except (OSError, ValueError, KeyError):
            continue                                  # an odd folder is no measurement
    if measured:
        seconds, what = max(measured)
        source = f"its iteration 0 {what}"
    else:
        seconds = pace.first_iteration_seconds()
        source = (f"its iteration 0 should take {seconds / 60:.1f} min here (one evaluation step timed "
                  "on this machine, full-length episodes)")
    if seconds * SAFETY <= hours * 3600:
        return ""
    return f"{source}, more than the {hours * 60:.1f} min the time budget leaves (with a margin of {SAFETY:g}x)"


def expand(config: str, seeds: Sequence[int], grid: Sequence[tuple[str, Sequence[str]]],
           overrides: Sequence[str], root: str | Path) -> list[RunSpec]:
    """The cross product of ``seeds`` and the ``grid`` values, every config checked first.

    ``grid``: (key, values) pairs; each run sets one value of every key. The folder label is
    the config's name followed by ``-key-value`` per grid key, as ``mbrl reproduce`` names
    its variants. Raises :class:`ConfigError` for any bad key or value, before any run.
    """
    from mbrl_lib.configs import load_config, parse_override
    from mbrl_lib.experiments.preflight import check_env_id

    if not seeds:
        raise ConfigError("--seeds: give at least one seed")
    keys = [key for key, _ in grid]
    if len(set(keys)) != len(keys):
        raise ConfigError(f"--grid: a key appears twice in {keys}")
    for key, values in grid:
        parse_override(f"{key}=0")                # an unknown key fails here, with suggestions
        if not values or any(v == "" for v in values):
            raise ConfigError(f"--grid {key}=...: give comma-separated values, e.g. {key}=1,2")
    name = load_config(config, list(overrides)).name
    resumable = tuple(o for o in overrides if o.split("=")[0] in RESUMABLE_KEYS)
    specs = []
    for combo in itertools.product(*[[(key, v) for v in values] for key, values in grid]):
        label = name + "".join(f"-{key}-{value}" for key, value in combo)
        run_overrides = tuple(overrides) + tuple(f"{key}={value}" for key, value in combo)
        for seed in seeds:
            spec = RunSpec(label, str(config), run_overrides, int(seed), str(root), resumable)
            check_env_id(load_spec_config(spec).env_id)    # every run's config, before any work
            specs.append(spec)
    return specs


def run_sweep(specs: Sequence[RunSpec], engine: str = "local", address: str | None = None,
              cpus_per_run: int = 1, hours: float | None = None) -> list[Outcome]:
    """Run every spec with ``engine`` (``local`` or ``ray``); prints a line per run as it
    starts, finishes or fails, and returns the outcomes in the order of ``specs``."""
    if engine == "local":
        return [_report(_guarded(spec, hours, announce=True)) for spec in specs]
    if engine == "ray":
        return _run_on_ray(specs, address, cpus_per_run, hours)
    raise ConfigError(f"--engine must be local or ray, got {engine!r}")


def _guarded(spec: RunSpec, hours: float | None, announce: bool = False) -> Outcome:
    """:func:`run_spec`, with a failure turned into an outcome (the other runs go on)."""
    if announce:
        print(f"[start   ] {spec.label}/seed{spec.seed}", flush=True)
    try:
        return run_spec(spec, hours)
    except KeyboardInterrupt:
        raise
    except BaseException as err:  # noqa: BLE001 - any failure of one run is reported, not fatal
        return Outcome(spec, "failed", error=f"{type(err).__name__}: {err}")


def _report(outcome: Outcome) -> Outcome:
    spec = outcome.spec
    where = f"{spec.label}/seed{spec.seed}"
    if outcome.state == "failed":
        print(f"[failed  ] {where} ({spec.out}): {outcome.error}", file=sys.stderr, flush=True)
    elif outcome.state == "skipped":
        print(f"[skipped ] {where}: finished already", flush=True)
    elif outcome.state == "locked":
        print(f"[locked  ] {where}: {outcome.error}; left to it", flush=True)
    else:
        print(f"[{outcome.state:8s}] {where}: final eval return {outcome.final_return:.2f}, "
              f"{outcome.seconds:.0f} s", flush=True)
    return outcome


def _import_ray():
    try:
        import ray
    except ImportError:
        raise ConfigError(RAY_MISSING) from None
    return ray


def _run_on_ray(specs: Sequence[RunSpec], address: str | None, cpus_per_run: int,
                hours: float | None) -> list[Outcome]:
    ray = _import_ray()
    if cpus_per_run < 1:
        raise ConfigError(f"--cpus-per-run must be >= 1, got {cpus_per_run}")
    if not ray.is_initialized():
        ray.init(address=address, log_to_driver=False)
    _check_shared_storage(ray, {spec.root for spec in specs})
    task = ray.remote(num_cpus=cpus_per_run)(_guarded)
    pending = {}
    for spec in specs:
        pending[task.remote(spec, hours)] = spec
        print(f"[submit  ] {spec.label}/seed{spec.seed} ({cpus_per_run} CPU)", flush=True)
    outcomes: dict[RunSpec, Outcome] = {}
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        spec = pending.pop(ready[0])
        try:
            outcome = ray.get(ready[0])
        except Exception as err:  # noqa: BLE001 - a worker that died (not the run's own error)
            outcome = Outcome(spec, "failed", error=f"{type(err).__name__}: {err}")
        outcomes[spec] = _report(outcome)
    return [outcomes[spec] for spec in specs]


def _probe(root: str) -> tuple[str, str]:
    """On one node: write and remove a file under ``root``; returns (node, problem or "")."""
    import os
    import platform
    import uuid

    node = platform.node()
    try:
        Path(root).mkdir(parents=True, exist_ok=True)
        probe = Path(root) / f".mbrl-sweep-probe-{uuid.uuid4().hex}"
        probe.write_text("ok")
        probe.unlink()
    except OSError as err:
        return node, f"cannot write to {root}: {err}"
    return node, "" if os.access(root, os.W_OK) else f"cannot write to {root}"


def _check_shared_storage(ray, roots: set[str]) -> None:
    """Fail before any run unless every alive node can write every sweep folder."""
    from ray.util.scheduling_strategies import NodeAffinitySchedulingStrategy

    probe = ray.remote(num_cpus=0)(_probe)
    checks = []
    for node in ray.nodes():
        if not node.get("Alive"):
            continue
        strategy = NodeAffinitySchedulingStrategy(node_id=node["NodeID"], soft=False)
        checks += [probe.options(scheduling_strategy=strategy).remote(root) for root in sorted(roots)]
    problems = [f"{node}: {problem}" for node, problem in ray.get(checks) if problem]
    if problems:
        raise ConfigError("the run folders must be on storage every Ray node can write (a shared "
                          "path given with --out): " + "; ".join(problems))


def summary_table(outcomes: Sequence[Outcome]) -> str:
    """A markdown table of the outcomes (run, state, final return, seconds, error)."""
    lines = ["| run | state | final eval return | seconds | error |", "| --- | --- | --- | --- | --- |"]
    for o in outcomes:
        ret = "" if o.final_return != o.final_return else f"{o.final_return:.2f}"
        lines.append(f"| {o.spec.label}/seed{o.spec.seed} | {o.state} | {ret} | {o.seconds:.0f} | "
                     f"{o.error[:120]} |")
    return "\n".join(lines) + "\n"


def parse_grid(items: Sequence[str]) -> list[tuple[str, list[str]]]:
    """``["mpc_horizon=5,10", "ensemble_size=1,3"]`` -> [(key, values), ...]."""
    grid = []
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--grid {item!r} must look like key=v1,v2,...")
        key, values = item.split("=", 1)
        grid.append((key.strip(), [v.strip() for v in values.split(",")]))
    return grid


__all__ = ["RunSpec", "Outcome", "expand", "parse_grid", "run_spec", "run_sweep", "status", "summary_table"]


