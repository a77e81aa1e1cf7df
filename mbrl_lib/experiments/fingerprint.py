"""Behavioural fingerprints: whether the code still does what it did when a run was made.

A list of files cannot tell a move from a change, and every real edit to a shared file marks
every run stale, whether it changes a number or not. A fingerprint asks the code instead: the
metrics of one tiny run of a *config family* (a shipped config with test-sized budgets: 2
iterations, tiny networks and planners, one thread, seed 1), hashed (SHA-256) over the columns
that carry results (:data:`RESULT_COLUMNS`, as metrics.csv writes them: six significant digits).
Two versions of the library whose tiny runs log the same numbers on the same kind of machine do
the same thing for that family, whichever files their code sits in.

float32 kernels add in an order that depends on the CPU, so a fingerprint holds on one kind of
machine (:func:`machine_slug`). The *golden file* of a machine,
``mbrl_lib/golden/metrics-<machine>.json``, holds the tiny runs' metrics of the code it is
committed with; ``tests/test_golden_metrics.py`` keeps it true on that machine. A run records
its family's fingerprint, measured on its own machine, when it starts (run_info.json, each
segment's ``behaviour``); the report compares it with the golden file of the same machine in
the checkout at hand. Equal: the code behaves for that family as it did when the run was made.

A family stands for the code paths of its configs, not for every number in them: a variant that
only changes a size the tiny run overrides (K, H, the number of iterations) shares its family's
fingerprint, and a change that alters only such a variant's behaviour is not seen.

Example (a fingerprint of the code at hand, a few seconds):
    >>> fp = measure("random_shooting_obstacles")  # doctest: +SKIP
    >>> sorted(fp)  # doctest: +SKIP
    ['family', 'machine', 'sha256']
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
import platform
import random
import re
import tempfile
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mbrl_lib.hardware import cpu_family_model, cpu_features, cpu_model

GOLDEN_DIR = Path(__file__).resolve().parents[1] / "golden"
"""The golden files, shipped with the library (the report reads them)."""

TINY_MPC = [
    "num_iters=2", "initial_batch_size=200", "batch_size=40", "num_agent_train_steps_per_iter=5",
    "hidden_size=16", "mpc_num_action_sequences=32", "mpc_horizon=3", "num_eval_trajectories=2",
    "ep_len=20", "num_envs=2", "train_batch_size=32",
]
TINY_MBPO = [
    "num_iters=2", "initial_batch_size=100", "batch_size=50", "sac_updates_per_iter=20", "sac_batch_size=32",
    "num_agent_train_steps_per_iter=5", "num_eval_trajectories=2", "ep_len=25", "num_envs=2",
    "hidden_size=16", "sac_hidden_size=16",
]
TINY_MBPO_PAPER = [
    "num_iters=2", "initial_batch_size=100", "batch_size=40", "model_train_every=20", "ep_len=25", "num_envs=2",
    "num_eval_trajectories=2", "ensemble_size=3", "model_num_elites=2", "num_layers=2", "hidden_size=16",
    "train_batch_size=32", "model_max_epochs=3", "mbpo_rollouts_per_train=30", "sac_updates_per_step=2",
    "sac_batch_size=32", "sac_hidden_size=16",
]
FAMILIES: dict[str, tuple[str, list[str]]] = {
    "model_only_cheetah": ("halfcheetah_0_iter", ["initial_batch_size=200", "num_agent_train_steps_per_iter=20",
                                                  "train_batch_size=32", "ep_len=50"]),
    "random_shooting_obstacles": ("obstacles_multi_iter", TINY_MPC),
    "random_shooting_reacher": ("reacher_multi_iter", TINY_MPC),
    "random_shooting_cheetah": ("halfcheetah_multi_iter", TINY_MPC),
    "first_assignment_cheetah": ("halfcheetah_2017_onpolicy", [
        "num_iters=2", "initial_batch_size=100", "batch_size=40", "model_train_epochs=1", "hidden_size=16",
        "mpc_num_action_sequences=32", "mpc_horizon=3", "ep_len=20", "num_envs=2", "train_batch_size=32"]),
    "cem_cheetah": ("halfcheetah_cem", TINY_MPC + ["cem_num_iters=2", "cem_num_elites=4"]),
    "icem_cheetah": ("halfcheetah_icem", TINY_MPC + ["cem_num_iters=2", "cem_num_elites=4"]),
    "mppi_cheetah": ("halfcheetah_mppi", TINY_MPC + ["mppi_num_iters=2"]),
    "pets_cheetah": ("halfcheetah_pets", TINY_MPC + ["mpc_num_action_sequences=16", "cem_num_iters=2",
                                                   "cem_num_elites=4"]),
    "cem_hopper": ("hopper_cem", TINY_MPC + ["cem_num_iters=2", "cem_num_elites=4"]),
    "mbpo_k0": ("halfcheetah_mbpo", TINY_MBPO + ["mbpo_rollout_length=0"]),
    "mbpo_k1": ("halfcheetah_mbpo", TINY_MBPO + ["mbpo_rollout_length=1"]),
    "mbpo_k10": ("halfcheetah_mbpo", TINY_MBPO + ["mbpo_rollout_length=10"]),
    "sac_hopper": ("hopper_sac", [c for c in TINY_MBPO if not c.startswith("ep_len")]),
    "mbpo_paper_cheetah_v5": ("halfcheetah_v5_mbpo_paper", TINY_MBPO_PAPER),
    "sac_steps_cheetah_v5": ("halfcheetah_v5_sac", TINY_MBPO_PAPER),
}
"""family -> (shipped config, overrides): every planner, both model heads, the three MBPO
rollout lengths, SAC alone, MBPO as its paper runs it and its SAC baseline, and every task the
configs use."""

STRUCTURAL_KEYS = ("algorithm", "env_id", "mpc_strategy", "model_head", "propagation", "evaluates",
                   "mbpo_rollout_length")
"""What decides a config's family: the code paths it takes (the loop, the task, the planner, the
model head, the propagation, whether it evaluates, MBPO's rollout length), not its sizes."""

RESULT_COLUMNS = ("iteration", "env_steps", "eval_return", "eval_return_std", "eval_ep_len", "train_return",
                  "dynamics_loss", "buffer_size", "model_buffer_size", "sac_critic_loss", "sac_actor_loss",
                  "sac_alpha", "sac_entropy", "sac_q_mean")
"""The metrics.csv columns a fingerprint hashes (those of them a family logs): the results, not
the bookkeeping, so that a new log column does not mark every run stale."""


def machine() -> dict[str, Any]:
    """What a fingerprint depends on: the CPU, its matmul flags, torch, and one thread."""
    return {"cpu": cpu_model(), "family_model": cpu_family_model(), "flags": cpu_features(),
            "machine": platform.machine(), "torch": torch.__version__.split("+")[0], "threads": 1}


def machine_slug(m: dict[str, Any] | None = None) -> str:
    """A file-name-safe name of a machine, e.g. ``amd-epyc-26-2-avx2-avx512f-avx512-bf16-torch-2-15-0``."""
    m = m or machine()
    text = f"{m['cpu']} {m['family_model']} {' '.join(m['flags'])} torch {m['torch']}"
    return re.sub(r"[^a-z0-9]+", "-", text.lower()).strip("-")


def golden_path(slug: str | None = None) -> Path:
    return GOLDEN_DIR / f"metrics-{slug or machine_slug()}.json"


def load_golden(slug: str | None = None) -> dict[str, Any] | None:
    """The golden file of machine ``slug`` (default: this one), or None where there is none."""
    path = golden_path(slug)
    return json.loads(path.read_text()) if path.exists() else None


def is_timing(column: str) -> bool:
    return "seconds" in column


def digest(rows: list[dict[str, float]]) -> str:
    """SHA-256 of the result columns of metrics rows (as :func:`read_metrics` gives them)."""
    def value(v: float) -> str:
        return "nan" if isinstance(v, float) and math.isnan(v) else repr(float(v))

    kept = [[[k, value(r[k])] for k in RESULT_COLUMNS if k in r] for r in rows]
    return hashlib.sha256(json.dumps(kept).encode()).hexdigest()


def _structure(values: dict[str, Any]) -> dict[str, Any]:
    """The :data:`STRUCTURAL_KEYS` of a resolved config (as a dict)."""
    out = {k: values.get(k) for k in STRUCTURAL_KEYS if k != "evaluates"}
    out["evaluates"] = int(values.get("num_eval_trajectories") or 0) > 0
    if out["algorithm"] not in ("mbpo", "mbpo_paper"):
        out.pop("mbpo_rollout_length")
    else:      # the planner's and propagation's fields do not reach an MBPO run
        for k in ("mpc_strategy", "propagation"):
            out.pop(k)
    return out


def family_of(cfg: dict[str, Any]) -> str | None:
    """The family whose code paths a run of the resolved config ``cfg`` takes, or None.

    Among the families whose shipped config agrees with ``cfg`` on :data:`STRUCTURAL_KEYS`, the
    one whose config ``cfg`` is named after (or built on, through ``base``) comes first.

    >>> family_of({"name": "reacher_ablation", "algorithm": "mpc", "env_id": "mbrl_lib/Reacher7DOF-v0",
    ...            "mpc_strategy": "random", "model_head": "deterministic", "propagation": "expectation",
    ...            "num_eval_trajectories": 5})
    'random_shooting_reacher'
    """
    wanted = _structure(cfg)
    matches = [f for f, structure in _family_structures() if structure == wanted]
    if not matches:
        return None
    chain = _config_chain(str(cfg.get("name", "")))
    return min(matches, key=lambda f: (FAMILIES[f][0] not in chain, f))


@functools.cache
def _family_structures() -> tuple[tuple[str, dict[str, Any]], ...]:
    """Each family's :data:`STRUCTURAL_KEYS`, from its resolved config, built once per process (the
    report asks :func:`family_of` for every committed run)."""
    from mbrl_lib.configs import load_config

    return tuple((f, _structure(load_config(name, overrides).to_dict())) for f, (name, overrides) in sorted(FAMILIES.items()))


def _config_chain(name: str) -> list[str]:
    """A shipped config's name and the names its ``base`` chain loads."""
    import yaml

    from mbrl_lib.configs import CONFIG_DIR

    chain: list[str] = []
    while name and name not in chain and (CONFIG_DIR / f"{name}.yaml").exists():
        chain.append(name)
        name = (yaml.safe_load((CONFIG_DIR / f"{name}.yaml").read_text()) or {}).get("base")
    return chain


def tiny_run(family: str, folder: Path) -> list[dict[str, float]]:
    """The tiny run of ``family`` into ``folder``: its metrics rows without the timing columns."""
    from mbrl_lib.configs import load_config
    from mbrl_lib.experiments.run_folder import read_metrics
    from mbrl_lib.experiments.runner import run_experiment

    name, overrides = FAMILIES[family]
    cfg = load_config(name, overrides + ["progress=false", "num_threads=1"], seed=1)
    run_experiment(cfg, folder, plots=False, log=False)
    return [{k: v for k, v in r.items() if not is_timing(k)} for r in read_metrics(folder / "metrics.csv")]


def measure(family: str) -> dict[str, str]:
    """The fingerprint of ``family`` for the code at hand on this machine: its tiny run made in a
    temporary folder, leaving the process's random states and torch threads as they were."""
    threads = torch.get_num_threads()
    states = torch.get_rng_state(), np.random.get_state(), random.getstate()
    try:
        with tempfile.TemporaryDirectory(prefix="mbrl-fingerprint-") as tmp:
            rows = tiny_run(family, Path(tmp) / family)
    finally:
        torch.set_num_threads(threads)
        torch.set_rng_state(states[0])
        np.random.set_state(states[1])
        random.setstate(states[2])
    return {"family": family, "machine": machine_slug(), "sha256": digest(rows)}


def fingerprint_wanted() -> bool:
    """Whether ``mbrl run`` / ``mbrl reproduce`` record fingerprints (``MBRL_FINGERPRINT=0``: no)."""
    import os

    return os.environ.get("MBRL_FINGERPRINT", "1") != "0"


def measure_config(cfg: Any) -> dict[str, Any]:
    """The fingerprint of the family of ``cfg`` (an :class:`~mbrl_lib.configs.ExperimentConfig`),
    measured here, for a run segment of run_info.json (``run_experiment(behaviour=...)``)."""
    family = family_of(cfg.to_dict())
    if family is None:
        return {"family": None, "why": "no config family takes this run's code paths"}
    return measure(family)


def golden_digest(family: str, slug: str) -> str | None:
    """The fingerprint of ``family`` in the golden file of machine ``slug``, or None."""
    golden = load_golden(slug)
    if golden is None or family not in golden.get("runs", {}):
        return None
    return digest(golden["runs"][family])


@dataclass(frozen=True)
class BehaviourCheck:
    """Whether the code at hand behaves, for a run's config family, as the code that made it."""

    state: str
    """``same``, ``changed`` or ``unknown``."""
    text: str
    """The state in words, naming the family (and why, where it is unknown)."""


def run_fingerprint(segment: dict[str, Any], cfg: dict[str, Any],
                    measured_later: dict[str, Any] | None = None) -> dict[str, Any] | None:
    """The fingerprint a run segment recorded when it started, or else the one measured later for
    its commit (:func:`measure_commits`, ``results/fingerprints.json``), or None."""
    if "behaviour" in segment:
        return segment["behaviour"]
    commit, family = segment.get("git_commit"), family_of(cfg)
    if not measured_later or not commit or family is None or segment.get("git_dirty"):
        return None
    sha = measured_later.get("commits", {}).get(commit, {}).get(family)
    if not isinstance(sha, str):
        return None
    return {"family": family, "machine": measured_later["machine"], "sha256": sha, "measured_later": True}


def behaviour_since(info: dict[str, Any], cfg: dict[str, Any],
                    measured_later: dict[str, Any] | None = None) -> BehaviourCheck:
    """Compare the fingerprint of a run's last segment (run_info.json ``info``, resolved config
    ``cfg``) with its family's golden one in this checkout; earlier segments whose fingerprint
    differs from the last one's are named too."""
    segments = info.get("segments") or [info]
    prints = [run_fingerprint(s, cfg, measured_later) for s in segments]
    last = prints[-1]
    if last is None:
        return BehaviourCheck("unknown", "no fingerprint")
    if last.get("family") is None:
        return BehaviourCheck("unknown", last.get("why", "no config family"))
    family = last["family"]
    now = golden_digest(family, last["machine"])
    if now is None:
        return BehaviourCheck("unknown", f"{family}: no golden metrics of its machine here")
    state = "same" if now == last["sha256"] else "changed"
    text = f"{state} ({family})"
    mixed = {p["sha256"] for p in prints if p is not None and p.get("machine") == last["machine"]}
    if len(mixed) > 1:
        text += "; its segments were made by code that behaved differently"
    return BehaviourCheck(state, text)


_AT_COMMIT = """
import json, pathlib, sys, tempfile
from mbrl_lib.experiments import load_config, run_experiment  # where every version of the library has them
from mbrl_lib.experiments.run_folder import read_metrics
out = {}
for family, (name, overrides) in json.loads(sys.argv[1]).items():
    try:
        cfg = load_config(name, overrides + ["progress=false", "num_threads=1"], seed=1)
        folder = pathlib.Path(tempfile.mkdtemp()) / family
        run_experiment(cfg, folder)
        out[family] = {"rows": read_metrics(folder / "metrics.csv")}
    except Exception as err:  # an older library that lacks a config, a key or a task
        out[family] = {"error": f"{type(err).__name__}: {err}"}
print("FINGERPRINTS " + json.dumps(out))
"""


def measure_at_commit(commit: str, families: list[str], root: Path | None = None) -> dict[str, str | dict]:
    """The fingerprints of ``families`` for the library as committed in ``commit`` (measured here,
    in a separate process that imports that commit's ``mbrl_lib``); where that library cannot
    run a family's tiny config, ``{"error": ...}`` instead."""
    import os
    import subprocess
    import sys
    import tarfile

    from mbrl_lib.experiments.git_provenance import _ROOT

    root = root or _ROOT
    with tempfile.TemporaryDirectory(prefix="mbrl-commit-") as tmp:
        archive = Path(tmp) / "lib.tar"
        subprocess.run(["git", "-C", str(root), "archive", "-o", str(archive), commit, "mbrl_lib"], check=True)
        with tarfile.open(archive) as tar:
            tar.extractall(tmp, filter="data")
        env = {**os.environ, "PYTHONPATH": tmp, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1",
               "MBRL_FINGERPRINT": "0", "MPLBACKEND": "Agg"}
        wanted = {f: FAMILIES[f] for f in families}
        proc = subprocess.run([sys.executable, "-c", _AT_COMMIT, json.dumps(wanted)], cwd=tmp, env=env,
                              capture_output=True, text=True, timeout=1800)
    line = next((x for x in proc.stdout.splitlines() if x.startswith("FINGERPRINTS ")), None)
    if line is None:
        tail = (proc.stderr.strip().splitlines() or ["no output"])[-1]
        return {f: {"error": f"the library of {commit[:8]} did not run: {tail}"} for f in families}
    out: dict[str, str | dict] = {}
    for family, result in json.loads(line.removeprefix("FINGERPRINTS ")).items():
        out[family] = digest(result["rows"]) if "rows" in result else result
    return out


def measure_commits(results: str | Path, table: str | Path | None = None) -> dict[str, Any]:
    """Measure, on this machine, the fingerprints of the commits that made the runs under
    ``results`` and recorded none, for their families; kept in ``table`` (default
    ``results/fingerprints.json``), which holds one machine's measurements, and returned.
    Commits already in the table are not measured again."""
    import yaml

    results = Path(results)
    table = Path(table) if table else results / "fingerprints.json"
    slug = machine_slug()
    data = json.loads(table.read_text()) if table.exists() else {}
    if data and data.get("machine") != slug:
        raise ValueError(f"{table} holds fingerprints measured on {data.get('machine')}; this machine is "
                         f"{slug}: measure on that machine, or into another table")
    data.update(machine=slug, about=(
        "Fingerprints (mbrl_lib.experiments.fingerprint) of the library at the commits that made the "
        "runs beside this file, measured later on one kind of machine, for runs that did not record one "
        "when they started"))
    commits: dict[str, dict] = data.setdefault("commits", {})
    wanted: dict[str, set[str]] = {}
    for info_path in sorted(results.glob("*/seed*/run_info.json")):
        info = json.loads(info_path.read_text())
        cfg = yaml.safe_load((info_path.parent / "config.yaml").read_text())
        family = family_of(cfg)
        for segment in info.get("segments") or [info]:
            commit = segment.get("git_commit")
            if family and commit and "behaviour" not in segment and family not in commits.get(commit, {}):
                wanted.setdefault(commit, set()).add(family)
    for commit, families in sorted(wanted.items()):
        commits.setdefault(commit, {}).update(measure_at_commit(commit, sorted(families)))
        table.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    return data


def load_measured(results: str | Path) -> dict[str, Any] | None:
    """``results/fingerprints.json`` (:func:`measure_commits`), or None."""
    path = Path(results) / "fingerprints.json"
    return json.loads(path.read_text()) if path.exists() else None


__all__ = ["FAMILIES", "GOLDEN_DIR", "RESULT_COLUMNS", "BehaviourCheck", "behaviour_since", "digest", "family_of",
           "golden_digest", "golden_path", "load_golden", "load_measured", "machine", "machine_slug", "measure",
           "measure_at_commit", "measure_commits", "run_fingerprint", "tiny_run"]


if __name__ == "__main__":
    import argparse

    parser = argparse.ArgumentParser(description="measure the fingerprints of the commits that made the "
                                                 "runs under RESULTS (into RESULTS/fingerprints.json)")
    parser.add_argument("results", nargs="?", default="results")
    done = measure_commits(parser.parse_args().results)
    print(json.dumps(done, indent=1, sort_keys=True))
