"""Golden metrics: a tiny run of every shipped config family, its logged metrics pinned.

A change that only moves or renames code (issue 49's redesign, say) must leave every value here
exactly as it is; a change that alters results shows up as the families it alters. The runs are
the shipped configs with test-sized budgets (2 iterations, or the config's one; tiny networks and
planners), so each takes seconds, and every column of ``metrics.csv`` but the timings is compared
(as written there: six significant digits).

The pinned values hold on one kind of machine. float32 matrix kernels add in an order that
depends on the CPU's instruction set, so another CPU gives other last digits, and training and
closed-loop planning turn those into other runs. Each golden file is named after the machine it
was made on and records it; on a machine with no golden file the test is skipped with the
command that records one. Record on a clean, committed tree, before the change you want to
check, and commit the file:

    MBRL_RECORD_GOLDEN=1 .venv/bin/pytest -q -p no:cacheprovider tests/test_golden_metrics.py
"""

from __future__ import annotations

import json
import math
import os
import platform
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from mbrl_lib.experiments import load_config, run_experiment
from mbrl_lib.experiments.run_folder import read_metrics
from mbrl_lib.hardware import cpu_family_model, cpu_features, cpu_model

GOLDEN_DIR = Path(__file__).resolve().parent / "golden"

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
# family -> (shipped config, overrides): every planner, both model heads, the three MBPO
# rollout lengths, SAC alone, and every task the configs use.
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
}


def _is_timing(column: str) -> bool:
    return "seconds" in column


def machine() -> dict:
    """What the pinned values depend on: the CPU, its matmul flags, torch, and one thread."""
    return {"cpu": cpu_model(), "family_model": cpu_family_model(), "flags": cpu_features(),
            "machine": platform.machine(), "torch": torch.__version__.split("+")[0], "threads": 1}


def golden_path() -> Path:
    m = machine()
    slug = re.sub(r"[^a-z0-9]+", "-", f"{m['cpu']} {m['family_model']} {' '.join(m['flags'])} "
                  f"torch {m['torch']}".lower()).strip("-")
    return GOLDEN_DIR / f"metrics-{slug}.json"


def tiny_run(family: str, tmp_path: Path) -> list[dict]:
    name, overrides = FAMILIES[family]
    cfg = load_config(name, overrides + ["progress=false", "num_threads=1"], seed=1)
    run_experiment(cfg, tmp_path / family, plots=False)
    rows = read_metrics(tmp_path / family / "metrics.csv")
    return [{k: v for k, v in r.items() if not _is_timing(k)} for r in rows]


def _same(a, b) -> bool:
    if isinstance(a, float) and isinstance(b, float) and math.isnan(a) and math.isnan(b):
        return True
    return a == b


RECORD = os.environ.get("MBRL_RECORD_GOLDEN") == "1"
_recorded: dict[str, list[dict]] = {}


@pytest.fixture(scope="module")
def golden():
    path = golden_path()
    if RECORD:
        yield None
        GOLDEN_DIR.mkdir(exist_ok=True)
        path.write_text(json.dumps({"machine": machine(), "runs": _recorded}, indent=1, sort_keys=True) + "\n")
        return
    if not path.exists():
        known = sorted(p.name for p in GOLDEN_DIR.glob("metrics-*.json"))
        pytest.skip(f"no golden metrics for this machine ({path.name}; recorded: {known}). Record them "
                    "on a clean tree with MBRL_RECORD_GOLDEN=1 pytest tests/test_golden_metrics.py")
    yield json.loads(path.read_text())


@pytest.mark.parametrize("family", sorted(FAMILIES))
def test_a_tiny_run_of_each_config_family_logs_its_golden_metrics(family, golden, tmp_path):
    rows = tiny_run(family, tmp_path)
    wanted = load_config(FAMILIES[family][0], FAMILIES[family][1]).num_iters
    assert len(rows) == wanted and all(np.isfinite(r["env_steps"]) for r in rows)
    if RECORD:
        _recorded[family] = rows
        return
    assert family in golden["runs"], f"{family} has no golden metrics yet: record them (see the module docstring)"
    pinned = golden["runs"][family]
    assert [sorted(r) for r in rows] == [sorted(r) for r in pinned], "the logged columns changed"
    changed = [(i, k, p[k], r[k]) for i, (r, p) in enumerate(zip(rows, pinned, strict=True))
               for k in p if not _same(r[k], p[k])]
    assert not changed, f"{family}: metrics differ from the golden run (iteration, column, pinned, now): {changed[:8]}"


def test_every_shipped_config_is_in_a_golden_family():
    from mbrl_lib.experiments import shipped_configs

    covered = {name for name, _ in FAMILIES.values()}
    # configs that only set shared defaults for others, and are run through them
    bases = {"obstacles_1_iter", "reacher_ablation", "halfcheetah_2017_random", "sac_halfcheetah_clipq"}
    assert set(shipped_configs()) - covered <= bases, set(shipped_configs()) - covered - bases
