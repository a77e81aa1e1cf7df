"""Golden metrics: a tiny run of every shipped config family, its logged metrics pinned.

A change that only moves or renames code (issue 49's redesign, say) must leave every value here
exactly as it is; a change that alters results shows up as the families it alters. The families
and their test-sized budgets are :data:`mbrl_lib.experiments.fingerprint.FAMILIES` (2 iterations,
or the config's one; tiny networks and planners), so each run takes seconds, and every column of
``metrics.csv`` but the timings is compared (as written there: six significant digits).

The pinned values hold on one kind of machine. float32 matrix kernels add in an order that
depends on the CPU's instruction set, so another CPU gives other last digits, and training and
closed-loop planning turn those into other runs. Each golden file (``mbrl_lib/golden/``) is named
after the machine it was made on and records it; on a machine with no golden file the test is
skipped with the command that records one. The report reads the same files: a run's recorded
fingerprint against its family's golden one says whether the code still behaves as when the run
was made (:mod:`mbrl_lib.experiments.fingerprint`). Record on a clean, committed tree, before the
change you want to check, and commit the file (re-recording after a change that alters results
marks the runs of the families it alters as made by other code):

    MBRL_RECORD_GOLDEN=1 .venv/bin/pytest -q -p no:cacheprovider tests/test_golden_metrics.py
"""

from __future__ import annotations

import json
import math
import os

import numpy as np
import pytest
import torch

from mbrl_lib.experiments import load_config
from mbrl_lib.experiments.fingerprint import (
    FAMILIES,
    GOLDEN_DIR,
    digest,
    family_of,
    golden_path,
    machine,
    measure,
    tiny_run,
)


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
    rows = tiny_run(family, tmp_path / family)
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


def test_each_familys_own_config_falls_in_that_family():
    for family, (name, overrides) in FAMILIES.items():
        assert family_of(load_config(name, overrides).to_dict()) == family


def test_a_fingerprint_is_the_golden_runs_digest_and_leaves_the_process_as_it_was(golden):
    family = "random_shooting_obstacles"
    torch.manual_seed(123)
    np.random.seed(7)
    threads = torch.get_num_threads()
    expected_torch, expected_np = torch.rand(3), np.random.rand(3)
    torch.manual_seed(123)
    np.random.seed(7)
    fp = measure(family)
    assert torch.equal(torch.rand(3), expected_torch) and np.array_equal(np.random.rand(3), expected_np)
    assert torch.get_num_threads() == threads
    assert fp["machine"] == golden_path().name.removeprefix("metrics-").removesuffix(".json")
    if not RECORD:
        assert fp["sha256"] == digest(golden["runs"][family])


def test_a_digest_reads_the_result_columns_only():
    row = {"iteration": 0.0, "env_steps": 10.0, "eval_return": 1.5, "eval_seconds": 3.0, "new_column": 1.0}
    assert digest([row]) == digest([{**row, "eval_seconds": 9.0, "new_column": 2.0}])
    assert digest([row]) != digest([{**row, "eval_return": 1.50001}])
    assert digest([{**row, "eval_return": float("nan")}]) != digest([row])
