"""Where and with which code each committed run was made, and whether the code at hand still
behaves as that code did (its fingerprint against its family's golden one,
:mod:`mbrl_lib.experiments.fingerprint`); where that cannot be told, which of the files its
results depend on changed since."""

from __future__ import annotations

import itertools
import json
from dataclasses import dataclass
from pathlib import Path

import yaml

from mbrl_lib.campaign.summaries import machine_name, run_dirs
from mbrl_lib.experiments.fingerprint import BehaviourCheck, behaviour_since, load_measured

# The code an experiment's results depend on, for "changed since" where no fingerprint can be
# compared: the task's own module and the shared code of its loop (edits that cannot reach a
# result, such as comments and docstrings, are left out by git_provenance.changed_since). A file
# moved since a run was made counts as added, so for runs older than a move this list misses it.
_SHARED_CODE = ("mbrl_lib/envs/tasks.py", "mbrl_lib/envs/spec.py", "mbrl_lib/envs/_common.py", "mbrl_lib/data", "mbrl_lib/models",
                "mbrl_lib/algorithms/base.py", "mbrl_lib/algorithms/episodes.py", "mbrl_lib/algorithms/seeding.py",
                "mbrl_lib/algorithms/model_fit.py", "mbrl_lib/experiments/skeleton.py",
                "mbrl_lib/configs/schema.py")
_ALGORITHM_CODE = {"mpc": ("mbrl_lib/planning", "mbrl_lib/algorithms/mpc.py"),
                   "mbpo": ("mbrl_lib/agents", "mbrl_lib/algorithms/mbpo.py")}



def _config_files(name: str) -> tuple[str, ...]:
    """The shipped YAML files a config of this name is made of: its own and those its ``base``
    chain loads; the whole configs folder when ``name`` is not a shipped config (a run of a
    YAML file elsewhere) or a file does not parse."""
    from mbrl_lib.configs import CONFIG_DIR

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
    from mbrl_lib.envs import SPECS

    spec = SPECS.get(cfg.get("env_id", ""))
    task = spec.code if spec is not None and spec.code else ("mbrl_lib/envs",)
    return (*task, *_SHARED_CODE, *_ALGORITHM_CODE.get(cfg.get("algorithm", "mpc"), ()),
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
    from mbrl_lib.experiments.git_provenance import changed_since

    run = Path(run)
    if measured_later is None:
        measured_later = load_measured(run.parent.parent)
    info = json.loads((run / "run_info.json").read_text()) if (run / "run_info.json").exists() else {}
    cfg = yaml.safe_load((run / "config.yaml").read_text())
    segments = info.get("segments") or [info]       # runs from before segments: one
    commits = tuple(dict.fromkeys(str(s.get("git_commit") or "?") for s in segments))
    machines = tuple(dict.fromkeys(machine_name(s) for s in segments))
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


__all__ = ["Provenance", "code_paths", "provenance", "provenance_table"]
