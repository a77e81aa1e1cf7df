"""Behavioural fingerprints: recorded when a run starts, compared by the report with the golden ones."""

from __future__ import annotations

import json

import pytest
import yaml

from mbrl_lib.campaign.provenance import provenance_table
from mbrl_lib.experiments import fingerprint as fp
from mbrl_lib.experiments import load_config, run_experiment
from mbrl_lib.experiments.git_provenance import code_version

FAMILY = "random_shooting_reacher"
ROWS = [{"iteration": 0.0, "env_steps": 200.0, "eval_return": -12.5, "dynamics_loss": 0.25}]


@pytest.fixture
def golden_here(tmp_path, monkeypatch):
    """A golden file of a made-up machine, in a folder of its own."""
    monkeypatch.setattr(fp, "GOLDEN_DIR", tmp_path / "golden")
    fp.GOLDEN_DIR.mkdir()
    fp.golden_path("test-machine").write_text(json.dumps({"runs": {FAMILY: ROWS}}))
    return "test-machine"


def _finished_run(results, name, segments):
    run = results / name / "seed1"
    run.mkdir(parents=True)
    cfg = load_config("reacher_multi_iter", ["num_iters=1"]).to_dict()
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    (run / "metrics.csv").write_text("iteration,env_steps,eval_return\n0,200,-12.5\n")
    (run / "run_info.json").write_text(json.dumps({"segments": segments}))
    return run


def _row(table: str, name: str) -> str:
    return next(line for line in table.splitlines() if line.startswith(f"| {name}/seed1 "))


def test_the_report_compares_a_runs_fingerprint_with_its_familys_golden_one(tmp_path, golden_here):
    results = tmp_path / "results"
    segment = {"git_commit": "0" * 40, "cpu": "AMD EPYC", "cpu_features": []}
    same = {"family": FAMILY, "machine": golden_here, "sha256": fp.digest(ROWS)}
    other = {**same, "sha256": fp.digest([{**ROWS[0], "eval_return": -13.0}])}
    _finished_run(results, "same", [{**segment, "behaviour": same}])
    _finished_run(results, "changed", [{**segment, "behaviour": other}])
    _finished_run(results, "mixed", [{**segment, "behaviour": other}, {**segment, "behaviour": same}])
    _finished_run(results, "elsewhere", [{**segment, "behaviour": {**same, "machine": "another-machine"}}])
    _finished_run(results, "old", [segment])
    table = provenance_table(results)
    assert _row(table, "same").endswith(f"| same ({FAMILY}) |")
    assert _row(table, "changed").endswith(f"| changed ({FAMILY}) |")
    assert "same" in _row(table, "mixed") and "segments were made by code that behaved differently" in _row(table, "mixed")
    assert "unknown (random_shooting_reacher: no golden metrics of its machine here)" in _row(table, "elsewhere")
    assert "unknown (no fingerprint); files changed since:" in _row(table, "old")


def test_a_fingerprint_measured_later_for_the_runs_commit_stands_in_for_a_recorded_one(tmp_path, golden_here):
    results = tmp_path / "results"
    commit = "1" * 40
    _finished_run(results, "old", [{"git_commit": commit, "cpu": "AMD EPYC", "cpu_features": []}])
    _finished_run(results, "dirty", [{"git_commit": commit, "git_dirty": True, "cpu": "AMD EPYC"}])
    (results / "fingerprints.json").write_text(json.dumps(
        {"machine": golden_here, "commits": {commit: {FAMILY: fp.digest(ROWS)}}}))
    table = provenance_table(results)
    assert _row(table, "old").endswith(f"| same ({FAMILY}) |")
    # uncommitted edits ran there: the commit's fingerprint does not describe that code
    assert "unknown (no fingerprint)" in _row(table, "dirty")


def test_a_run_records_the_fingerprint_it_is_given_and_measuring_it_changes_no_number(tmp_path):
    cfg = load_config("obstacles_multi_iter", fp.FAMILIES["random_shooting_obstacles"][1]
                      + ["num_iters=1", "progress=false", "num_threads=1"], seed=3)
    run_experiment(cfg, tmp_path / "run", plots=False, log=False, behaviour=fp.measure_config(cfg))
    segment = json.loads((tmp_path / "run" / "run_info.json").read_text())["segments"][-1]
    assert segment["behaviour"] == fp.measure("random_shooting_obstacles")
    assert segment["behaviour"]["family"] == "random_shooting_obstacles" and len(segment["behaviour"]["sha256"]) == 64
    run_experiment(cfg, tmp_path / "plain", plots=False, log=False)
    assert "behaviour" not in json.loads((tmp_path / "plain" / "run_info.json").read_text())["segments"][-1]
    # a fingerprint run before the run changes none of its numbers
    assert (tmp_path / "run" / "model_loss.csv").read_text() == (tmp_path / "plain" / "model_loss.csv").read_text()


def test_the_command_line_records_fingerprints_unless_told_not_to(monkeypatch):
    from mbrl_lib.experiments.fingerprint import fingerprint_wanted

    monkeypatch.setenv("MBRL_FINGERPRINT", "1")
    assert fingerprint_wanted()
    monkeypatch.setenv("MBRL_FINGERPRINT", "0")
    assert not fingerprint_wanted()


def test_a_config_no_family_takes_has_none():
    cfg = load_config("halfcheetah_pets", ["propagation=expectation"]).to_dict()
    assert fp.family_of(cfg) is None


@pytest.mark.slow  # a subprocess that imports torch and runs every family's tiny run
def test_measuring_the_checked_out_commit_in_another_process_gives_the_fingerprint_measured_here():
    code = code_version()
    if not code["git_commit"] or code["git_dirty"] is not False:
        pytest.skip("needs a clean git checkout of mbrl_lib (the commit must hold the code that runs)")
    family = "random_shooting_obstacles"
    assert fp.measure_at_commit(code["git_commit"], [family]) == {family: fp.measure(family)["sha256"]}


@pytest.mark.slow  # a subprocess that imports torch and runs every family's tiny run
def test_a_commit_from_before_the_redesign_is_measured_with_its_own_library():
    # 9456242 predates the moves (no mbrl_lib.configs package): the script must import only what
    # every version of the library has
    from mbrl_lib.experiments.git_provenance import changed_since

    if changed_since("9456242", ("mbrl_lib/envs",)) is None:
        pytest.skip("not a git checkout with the full history")
    out = fp.measure_at_commit("9456242", ["random_shooting_obstacles"])
    assert isinstance(out["random_shooting_obstacles"], str), out
