"""The ``mbrl`` command line.

    mbrl run CONFIG [--seed N] [--out DIR] [--set key=value ...] [--hours H]   run an experiment
    mbrl run [CONFIG] --resume DIR [--hours H]                      continue an interrupted run
    mbrl plot DIR [DIR ...] [--metric eval_return] [--output FILE]  learning curves of run folders
    mbrl report RESULTS_DIR [--output FILE]                         results table vs expectations
    mbrl reproduce [--only NAME [--exact]] [--seeds 1,2,3] [--hours H] [--engine local|ray] [--dry-run] [--beyond]
                                                                    every full-scale run into results/
    mbrl sweep CONFIG --seeds 1 2 3 [--grid key=v1,v2]... [--set key=value]... --out DIR
               [--engine local|ray] [--address ADDRESS] [--cpus-per-run N]   seeds x grid, one folder each
    mbrl configs                                                    list the shipped configs

CONFIG is a YAML path or the name of a shipped config (``mbrl configs`` lists them).
"""

from __future__ import annotations

import argparse
import shlex
import sys
from pathlib import Path


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="mbrl", description="Model-based RL experiments from the book.")
    sub = p.add_subparsers(dest="command", required=True)

    run = sub.add_parser("run", help="run an experiment config into a run folder")
    run.add_argument("config", nargs="?", help="shipped config name or YAML path")
    run.add_argument("--seed", type=int, default=None, help="random seed (overrides the config)")
    run.add_argument("--out", default=None, help="run folder (default runs/<name>/seed<seed>)")
    run.add_argument("--set", dest="overrides", action="extend", nargs="+", default=[], metavar="KEY=VALUE",
                     help="override config keys (--set a=1 b=2, or --set repeated)")
    run.add_argument("--resume", default=None, metavar="DIR", help="continue the run in DIR")
    run.add_argument("--no-progress", action="store_true", help="print one line per iteration instead of bars")
    run.add_argument("--hours", type=_hours, default=None, metavar="H",
                     help="time budget: stop at the last iteration boundary that fits (MPC: or after an "
                          "iteration's data collection), resumable; estimates made on another machine "
                          "are rescaled to this one, and an MPC run's iteration 0 is estimated from one "
                          "planning step timed here")
    run.add_argument("--discard-checkpoint-when-done", action="store_true",
                     help="remove the checkpoints once the last iteration is done (logs stay)")

    plot = sub.add_parser("plot", help="draw learning curves of one or more run folders")
    plot.add_argument("dirs", nargs="+", help="run folders")
    plot.add_argument("--metric", default="eval_return", help="metrics.csv column (or 'model_loss')")
    plot.add_argument("--x", default="iteration", help="x axis column (iteration or env_steps)")
    plot.add_argument("--title", default=None)
    plot.add_argument("--output", default="learning_curves.png", help="PNG file to write")

    report = sub.add_parser("report", help="markdown table of committed results vs the assignments")
    report.add_argument("results", nargs="?", default="results", help="results folder")
    report.add_argument("--output", default=None, help="write the table here instead of stdout")
    report.add_argument("--details", action="store_true",
                        help="add unfinished runs, provenance (commits, machines, code changed since) "
                             "and per-iteration evaluation statistics")

    rep = sub.add_parser("reproduce", help="run every full-scale experiment into results/ (resumes)")
    rep.add_argument("--results", default="results", help="results folder")
    rep.add_argument("--only", default=None, help="only experiments whose name contains this")
    rep.add_argument("--exact", action="store_true",
                     help="--only names one experiment exactly (not the variants that contain its name)")
    rep.add_argument("--seeds", default="1", help="comma-separated seeds (default 1)")
    rep.add_argument("--set", dest="overrides", action="extend", nargs="+", default=[], metavar="KEY=VALUE",
                     help="extra overrides for every run (e.g. num_threads=1)")
    rep.add_argument("--hours", type=_hours, default=None, metavar="H",
                     help="time budget for the whole queue: each run stops at an iteration boundary "
                          "(MPC: or after an iteration's data collection); a missing run whose "
                          "iteration 0 would not fit in what is left (from other seeds, rescaled to "
                          "this machine, or from one planning step timed here) is not started")
    rep.add_argument("--dry-run", action="store_true", help="print the commands and their state only")
    rep.add_argument("--beyond", action="store_true",
                     help="the experiments past the assignments (iCEM, MPPI, PETS) instead")
    _engine_arguments(rep)

    sweep = sub.add_parser("sweep", help="the cross product of seeds and grid values, here or on a Ray cluster")
    sweep.add_argument("config", help="shipped config name or YAML path")
    sweep.add_argument("--seeds", type=int, nargs="+", required=True, metavar="N", help="seeds, e.g. --seeds 1 2 3")
    sweep.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2,...",
                       help="a config key and its values (repeat for more keys: their cross product)")
    sweep.add_argument("--set", dest="overrides", action="extend", nargs="+", default=[], metavar="KEY=VALUE",
                       help="overrides for every run")
    sweep.add_argument("--out", required=True, help="folder for the run folders (shared storage for a cluster)")
    sweep.add_argument("--hours", type=_hours, default=None, metavar="H",
                       help="time budget of each run: it stops at an iteration boundary, resumable")
    _engine_arguments(sweep)

    sub.add_parser("configs", help="list the shipped configs")
    return p


def _engine_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--engine", choices=("local", "ray"), default="local",
                   help="local: one run after another in this process; ray: one Ray task per run")
    p.add_argument("--address", default=None,
                   help="Ray cluster to join (e.g. auto, or HEAD:6379); default: start a local Ray")
    p.add_argument("--cpus-per-run", type=int, default=1, metavar="N",
                   help="CPUs Ray reserves for each run (and its torch threads, unless --set num_threads)")


def _sweep(args) -> int:
    from mbrl_lib.campaign.report import write_report
    from mbrl_lib.campaign.sweep import expand, parse_grid, run_sweep, summary_table

    overrides = list(args.overrides)
    if args.engine == "ray" and not any(o.startswith("num_threads=") for o in overrides):
        overrides.append(f"num_threads={args.cpus_per_run}")
    specs = expand(args.config, args.seeds, parse_grid(args.grid), overrides, args.out)
    print(f"sweep: {len(specs)} runs into {args.out} ({args.engine})", flush=True)
    outcomes = run_sweep(specs, args.engine, args.address, args.cpus_per_run, args.hours)
    print("\n" + summary_table(outcomes))
    print(write_report(args.out))
    return 1 if any(o.state == "failed" for o in outcomes) else 0


def _hours(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--hours must be a number of hours, got {text!r}") from None
    if not (0 < value < float("inf")):
        raise argparse.ArgumentTypeError(f"--hours must be positive and finite, got {text!r}")
    return value


def _run(args) -> int:
    from mbrl_lib.configs import ConfigError, load_config
    from mbrl_lib.experiments.fingerprint import fingerprint_wanted, measure_config
    from mbrl_lib.experiments.runner import run_experiment

    overrides = list(args.overrides)
    if args.no_progress:
        overrides.append("progress=false")
    if args.resume and args.out:
        raise ConfigError(f"--out {args.out} beside --resume {args.resume}: a resumed run stays in its "
                          "own folder; give only --resume")
    if args.resume:
        args.run_folder = args.resume
        stored = Path(args.resume) / "config.yaml"
        if not stored.exists():
            raise FileNotFoundError(f"--resume {args.resume}: no config.yaml there; is it a run folder?")
        # without CONFIG the folder's own resolved config is used
        cfg = load_config(args.config or stored, overrides, seed=args.seed)
        rows = run_experiment(cfg, args.resume, resume=True, command=args.command_line, hours=args.hours,
                              discard_checkpoint_when_done=args.discard_checkpoint_when_done,
                              behaviour=measure_config(cfg) if fingerprint_wanted() else None)
        out = args.resume
    else:
        if args.config is None:
            stray = [o for o in args.overrides if "=" not in o]
            hint = (f" ({stray[0]!r} was read as a --set value: put CONFIG before --set)" if stray else "")
            raise SystemExit("mbrl run: give a CONFIG (a shipped name or a YAML path); "
                             f"'mbrl configs' lists them{hint}")
        cfg = load_config(args.config, overrides, seed=args.seed)
        from mbrl_lib.experiments.runner import default_out_dir

        out = args.run_folder = args.out or default_out_dir(cfg)
        rows = run_experiment(cfg, out, command=args.command_line, hours=args.hours,
                              discard_checkpoint_when_done=args.discard_checkpoint_when_done,
                              behaviour=measure_config(cfg) if fingerprint_wanted() else None)
    last = rows[-1] if rows else {}
    print(f"run folder: {out}")
    if last:
        print(f"final iteration {int(last['iteration'])}: eval_return {last['eval_return']:.2f}, "
              f"dynamics_loss {last['dynamics_loss']:.4f}, env_steps {int(last['env_steps'])}, "
              f"wall {last['wall_seconds']:.0f} s")
    return 0


def _plot(args) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mbrl_lib.configs import ConfigError
    from mbrl_lib.experiments.plots import plot_model_loss, plot_runs

    fig, ax = plt.subplots(figsize=(7, 4.5))
    try:
        if args.metric == "model_loss":
            plot_model_loss(args.dirs, ax=ax, title=args.title)
        else:
            plot_runs(args.dirs, args.metric, x=args.x, ax=ax, title=args.title)
    except ValueError as err:   # a metric or label the run folders do not have
        raise ConfigError(str(err)) from None
    fig.tight_layout()
    fig.savefig(args.output, dpi=110)
    print(f"wrote {args.output}")
    return 0


def _report(args) -> int:
    from mbrl_lib.campaign.report import write_report

    if not Path(args.results).is_dir():
        raise FileNotFoundError(f"{args.results}: no such results folder")
    text = write_report(args.results, details=args.details)
    if args.output:
        Path(args.output).write_text(text, encoding="utf-8")
        print(f"wrote {args.output}")
    else:
        print(text)
    return 0


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else list(argv)
    args = _parser().parse_args(argv)
    args.command_line = shlex.join(["mbrl", *argv])
    from mbrl_lib.configs import ConfigError
    from mbrl_lib.errors import NumericalError
    from mbrl_lib.experiments.run_folder import CheckpointError, StorageError
    from mbrl_lib.experiments.run_lock import RunLocked
    from mbrl_lib.experiments.signals import graceful_stop

    try:
        with graceful_stop():    # SIGTERM and SIGINT: stop at a safe point, keep the checkpoint
            return _command(args)
    except (ConfigError, FileNotFoundError, FileExistsError, CheckpointError, RunLocked, StorageError) as err:
        # what the user can fix: one line, no traceback (anything else is a bug: traceback)
        print(f"mbrl {args.command}: error: {err}", file=sys.stderr)
        return 2
    except NumericalError as err:
        print(f"mbrl {args.command}: stopped: {err}", file=sys.stderr)
        return 3
    except KeyboardInterrupt as err:       # Ctrl-C, or signals.Stopped (SIGTERM, SIGINT)
        folder = getattr(err, "run_folder", None) or getattr(args, "run_folder", None)
        what = f"stopped by {err.name}" if hasattr(err, "name") else "interrupted"
        hints = [f"mbrl run --resume {folder}"] if folder else []
        if args.command == "reproduce":
            hints.append("mbrl reproduce (it resumes unfinished runs)")
        elif args.command == "sweep":
            hints.append("the same mbrl sweep command (it resumes unfinished runs)")
        where = f" ({folder} keeps its last verified checkpoint)" if folder else ""
        print(f"\nmbrl {args.command}: {what}{where}; continue with: {' or '.join(hints) or 'the same command'}",
              file=sys.stderr)
        return getattr(err, "exit_code", 130)


def _command(args) -> int:
    """Run the chosen subcommand; its errors are turned into exit codes by :func:`main`."""
    if args.command == "run":
        return _run(args)
    if args.command == "plot":
        return _plot(args)
    if args.command == "report":
        return _report(args)
    if args.command == "reproduce":
        from mbrl_lib.campaign.reproduce import reproduce

        seeds = tuple(int(x) for x in args.seeds.split(","))
        return reproduce(args.results, args.only, seeds, args.dry_run, tuple(args.overrides), args.hours,
                         args.engine, args.address, args.cpus_per_run, args.beyond, args.exact)
    if args.command == "sweep":
        return _sweep(args)
    if args.command == "configs":
        from mbrl_lib.configs import shipped_configs

        print("\n".join(shipped_configs()))
        return 0
    return 1


if __name__ == "__main__":
    sys.exit(main())
