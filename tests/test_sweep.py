"""Sweeps of seeds x grid values, locally and as Ray tasks on a local Ray instance."""

from __future__ import annotations

import json
import sys

import pytest

from mbrl_lib.campaign.sweep import expand, parse_grid, run_sweep
from mbrl_lib.cli import main as mbrl
from mbrl_lib.configs import ConfigError
from mbrl_lib.experiments import budget as budget_module
from mbrl_lib.experiments import load_config, run_experiment
from mbrl_lib.experiments.run_folder import read_metrics

TINY = [
    "initial_batch_size=200", "batch_size=40", "num_agent_train_steps_per_iter=5", "hidden_size=16",
    "mpc_num_action_sequences=32", "num_eval_trajectories=2", "ep_len=20", "num_envs=2",
    "num_threads=1", "train_batch_size=32", "num_iters=2",
]
GRID = [("mpc_horizon", ["2", "3"])]
KEYS = ("env_steps", "dynamics_loss", "eval_return", "buffer_size")


def test_expand_names_folders_as_reproduce_does(tmp_path):
    specs = expand("obstacles_1_iter", [1, 2], parse_grid(["mpc_horizon=2,3", "ensemble_size=1,3"]), TINY, tmp_path)
    assert len(specs) == 8
    assert specs[0].out == tmp_path / "obstacles_1_iter-mpc_horizon-2-ensemble_size-1" / "seed1"
    assert specs[0].command()[:4] == ["mbrl", "run", "obstacles_1_iter", "--seed"]
    assert "mpc_horizon=2" in specs[0].overrides and "ensemble_size=1" in specs[0].overrides
    with pytest.raises(ConfigError, match="unknown config key 'mpc_horizn'"):
        expand("obstacles_1_iter", [1], parse_grid(["mpc_horizn=2,3"]), TINY, tmp_path)
    with pytest.raises(ConfigError, match="mpc_strategy must be"):
        expand("obstacles_1_iter", [1], parse_grid(["mpc_strategy=random,cme"]), TINY, tmp_path)
    with pytest.raises(ConfigError, match="must look like key=v1,v2"):
        parse_grid(["mpc_horizon"])
    assert not any(tmp_path.iterdir())                 # a bad sweep stops before any run


def test_without_ray_the_message_says_how_to_install_it(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)     # as if ray were not installed
    specs = expand("obstacles_1_iter", [1], [], TINY, tmp_path)
    with pytest.raises(ConfigError, match=r"pip install 'mbrl_lib\[ray\]'"):
        run_sweep(specs, engine="ray")


@pytest.mark.slow  # real processes or a run made in a fixture: make test runs it, make test-fast does not
def test_cli_sweep_runs_locally_and_resubmits_as_nothing_to_do(tmp_path, capsys):
    args = ["sweep", "obstacles_1_iter", "--seeds", "1", "--grid", "mpc_horizon=2,3", "--out", str(tmp_path),
            "--set", *TINY]
    assert mbrl(args) == 0
    out = capsys.readouterr().out
    assert "[finished] obstacles_1_iter-mpc_horizon-2/seed1" in out and "| experiment |" in out
    assert mbrl(args) == 0
    assert capsys.readouterr().out.count("[skipped ]") == 2
    assert mbrl(["sweep", "obstacles_1_iter", "--seeds", "1", "--grid", "nope=1,2", "--out", str(tmp_path)]) == 2


@pytest.fixture(scope="module")
def local_ray():
    ray = pytest.importorskip("ray", reason="ray is an optional extra (pip install 'mbrl_lib[ray]')")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


@pytest.mark.slow  # real processes, several seconds: make test runs it, make test-fast does not
def test_a_sweep_on_ray_equals_the_local_one_resumes_skips_and_reports_failures(local_ray, tmp_path,
                                                                                   monkeypatch, capsys):
    local = run_sweep(expand("obstacles_1_iter", [1, 2], GRID, TINY, tmp_path / "local"), engine="local")
    assert [o.state for o in local] == ["finished"] * 4
    ray_specs = expand("obstacles_1_iter", [1, 2], GRID, TINY, tmp_path / "ray")
    # one run was interrupted after its first iteration (a time budget ran out)
    real = budget_module.estimate_iteration_seconds
    monkeypatch.setattr(budget_module, "estimate_iteration_seconds",
                        lambda cfg, rows: 7200.0 if rows else real(cfg, rows))
    cut = ray_specs[1]
    run_experiment(load_config(cut.config, list(cut.overrides), seed=cut.seed), cut.out, hours=1.0)
    monkeypatch.undo()
    assert len(read_metrics(cut.out / "metrics.csv")) == 1
    outcomes = run_sweep(ray_specs, engine="ray", cpus_per_run=1)
    assert [o.state for o in outcomes] == ["finished"] * 4
    for a, b in zip(local, outcomes, strict=True):
        rows_a, rows_b = read_metrics(a.spec.out / "metrics.csv"), read_metrics(b.spec.out / "metrics.csv")
        assert len(rows_a) == len(rows_b) == 2
        for ra, rb in zip(rows_a, rows_b, strict=True):
            for key in KEYS:
                assert ra[key] == pytest.approx(rb[key], rel=1e-6, abs=1e-7), (b.spec.label, key)
    segments = json.loads((cut.out / "run_info.json").read_text())["segments"]
    assert [s["stopped"] for s in segments] == ["budget", "finished"]      # resumed, not restarted
    assert [o.state for o in run_sweep(ray_specs, engine="ray")] == ["skipped"] * 4
    # a run that fails is reported with its folder and error; the other one goes on
    failing = expand("obstacles_1_iter", [1], [("learning_rate", ["1e-3", "1e6"])],
                     TINY + ["num_agent_train_steps_per_iter=200"], tmp_path / "fail")
    capsys.readouterr()
    states = run_sweep(failing, engine="ray")
    assert [o.state for o in states] == ["finished", "failed"]
    assert "NumericalError" in states[1].error and "diverged" in states[1].error
    assert f"({failing[1].out})" in capsys.readouterr().err


@pytest.mark.slow  # real processes or a run made in a fixture: make test runs it, make test-fast does not
def test_a_folder_that_a_node_cannot_write_stops_the_sweep_before_any_run(local_ray, tmp_path):
    blocker = tmp_path / "a_file"
    blocker.write_text("not a folder")
    specs = expand("obstacles_1_iter", [1], [], TINY, blocker / "runs")
    with pytest.raises(ConfigError, match="storage every Ray node can write"):
        run_sweep(specs, engine="ray")
