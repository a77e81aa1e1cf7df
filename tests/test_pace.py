"""Time estimates across machines: iterations measured elsewhere are rescaled by a probe here."""

import json
import math
import shutil

import pytest
import torch
import yaml

from mbrl_lib.campaign.sweep import RunSpec, _first_iteration_too_long
from mbrl_lib.experiments import budget as budget_module
from mbrl_lib.experiments import load_config, run_experiment
from mbrl_lib.experiments import pace as pace_module
from mbrl_lib.experiments.budget import Budget
from mbrl_lib.experiments.pace import (
    PlanningPace,
    iteration_segment,
    measure_eval_step_seconds,
    recorded_eval_step_seconds,
    segment_machine,
    this_machine,
)
from mbrl_lib.experiments.run_folder import RunFolder, read_metrics

TINY = [
    "initial_batch_size=200", "batch_size=40", "num_agent_train_steps_per_iter=5", "hidden_size=16",
    "mpc_num_action_sequences=32", "mpc_horizon=3", "num_eval_trajectories=2", "ep_len=20",
    "num_envs=2", "progress=false", "num_threads=1", "train_batch_size=32",
]


def tiny(iters=2):
    return load_config("obstacles_1_iter", TINY + [f"num_iters={iters}"])


def other_segment(start, done, cpu="Other CPU"):
    return {"cpu": cpu, "cpu_features": ["avx2"], "torch_threads": 1, "start_iteration": start,
            "iterations_done": done}


def never(cfg):
    raise AssertionError("the probe ran, but nothing needed rescaling")


def test_each_iteration_belongs_to_the_segment_that_finished_it():
    # segment 1 finished iterations 0-1 and collected iteration 2's data; segment 2 finished 2-4
    info = {"segments": [other_segment(0, 2, "A"), other_segment(2, 5, "B")]}
    assert [iteration_segment(info, i)["cpu"] for i in range(5)] == ["A", "A", "B", "B", "B"]
    assert iteration_segment(info, 5) is None and iteration_segment({}, 0) is None
    assert segment_machine({"cpu": "A"}) is None          # a segment recorded before the fields


def test_an_iteration_made_on_this_machine_is_not_rescaled_and_not_probed():
    cfg = tiny()
    here = this_machine(cfg.num_threads)
    seg = {"cpu": here[0], "cpu_features": list(here[1]), "torch_threads": here[2]}
    assert PlanningPace(cfg, probe=never).factor({"eval_seconds": 9, "eval_ep_len": 3}, seg) == (1.0, "")


def test_cpus_of_one_name_are_told_apart_by_family_and_model(monkeypatch):
    # two VMs that both say "AMD EPYC [avx2]" differed 3x in matmul speed
    import mbrl_lib.hardware as hw

    monkeypatch.setattr(hw, "_cpuinfo", lambda: (
        "processor\t: 0\nvendor_id\t: AuthenticAMD\ncpu family\t: 23\nmodel\t\t: 1\n"
        "model name\t: AMD EPYC\nflags\t\t: fpu avx2\n\n"
        "processor\t: 1\ncpu family\t: 99\nmodel\t\t: 9\n"))
    assert hw.cpu_family_model() == "23/1"                   # the first processor's, not "model name"
    here = this_machine(1)
    assert here == ("AMD EPYC (family 23/1)", ("avx2",), 1)
    same = {"cpu": "AMD EPYC", "cpu_family_model": "23/1", "cpu_features": ["avx2"], "torch_threads": 1}
    assert segment_machine(same) == here
    assert segment_machine({**same, "cpu_family_model": "23/49"}) != here
    old = {k: v for k, v in same.items() if k != "cpu_family_model"}   # recorded before the numbers
    assert segment_machine(old) == ("AMD EPYC", ("avx2",), 1) != here
    monkeypatch.setattr(hw, "_cpuinfo", lambda: "model name\t: X\n")
    assert hw.cpu_family_model() == ""


def test_an_iteration_from_another_machine_is_rescaled_by_one_evaluation_step():
    cfg = tiny()
    calls = []
    pace = PlanningPace(cfg, probe=lambda c: calls.append(c) or 0.5)
    row = {"eval_seconds": "100", "eval_ep_len": "50"}             # 2 s per step there, as csv text
    assert recorded_eval_step_seconds(row) == 2.0
    factor, basis = pace.factor(row, other_segment(0, 1))
    assert factor == pytest.approx(0.25)
    assert "Other CPU [avx2], 1 thread" in basis and "2 s there, 0.5 s on" in basis
    pace.factor(row, other_segment(0, 1))
    assert len(calls) == 1                                         # probed once
    # no evaluation recorded, or a run that does not plan: said, and left as it is
    assert pace.factor({"eval_seconds": "0"}, other_segment(0, 1))[0] == 1.0
    sac = load_config("hopper_sac")
    assert PlanningPace(sac, probe=never).factor(row, other_segment(0, 1)) == (
        1.0, " (measured on Other CPU [avx2], 1 thread; runs that do not plan are not rescaled)")


def test_the_probe_plans_for_real_and_leaves_the_process_as_it_was():
    cfg = tiny()
    threads, rng = torch.get_num_threads(), torch.get_rng_state()
    seconds = measure_eval_step_seconds(cfg, rounds=2)
    assert 0 < seconds < 5
    assert torch.get_num_threads() == threads and torch.equal(torch.get_rng_state(), rng)
    # the first iteration's estimate: ep_len steps of it
    pace = PlanningPace(cfg, probe=lambda c: 0.01)
    assert pace.first_iteration_seconds() == pytest.approx(20 * 0.01)
    with pytest.raises(ValueError, match="does not plan"):
        measure_eval_step_seconds(load_config("hopper_sac"))


def test_the_budget_rescales_and_estimates_a_first_iteration():
    cfg = tiny()
    rows = [{"iteration": 1, "iter_seconds": 7200.0, "collect_seconds": 0.0}]
    budget = Budget(1.0)
    assert not budget.allows(cfg, 2, rows)                       # 2 h measured elsewhere, 1 h left
    budget = Budget(1.0, rescale=lambda rows: (0.25, " (rescaled)"))
    assert budget.allows(cfg, 2, rows)                           # 0.5 h here (x 1.15 margin)
    budget = Budget(1.0, rescale=lambda rows: (0.6, " (rescaled)"))
    assert not budget.allows(cfg, 2, rows) and budget.reason.endswith("estimated at 82.8 min (rescaled)")
    budget = Budget(1.0, first_iteration=lambda: 7200.0)
    assert not budget.allows(cfg, 0, [], part="collect")         # refused before its data collection
    assert budget.reason.endswith("iteration 0 is estimated at 138.0 min (from one evaluation step timed "
                                  "on this machine, full-length episodes)")
    assert Budget(1.0, first_iteration=lambda: 60.0).allows(cfg, 0, [], part="collect")


def test_a_run_that_cannot_fit_its_first_iteration_stops_before_it_and_resumes(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    monkeypatch.setattr(pace_module, "measure_eval_step_seconds", lambda cfg: 3600.0)  # 20 h for 20 steps
    assert run_experiment(tiny(), out, hours=1.0) == []
    err = capsys.readouterr().err
    assert "stopped before iteration 0 of 2" in err and "full-length episodes" in err
    assert not (out / "metrics.csv").exists() and RunFolder(out).checkpoint_folders() == []
    monkeypatch.undo()
    assert len(run_experiment(tiny(), out, resume=True)) == 2


def test_a_resumed_run_rescales_what_another_machine_measured(tmp_path, monkeypatch, capsys):
    out = tmp_path / "run"
    # iteration 0 made here, then the budget stops the run before iteration 1
    for name in ("estimate_iteration_seconds", "estimate_collection_seconds"):
        monkeypatch.setattr(budget_module, name, lambda cfg, rows: 7200.0 if rows else 0.0)
    monkeypatch.setattr(pace_module, "measure_eval_step_seconds", lambda cfg: 1e-3)
    assert len(run_experiment(tiny(), out, hours=1.0)) == 1
    monkeypatch.undo()
    # as if iteration 0 had been made on another machine, at least 1,000x faster at planning than
    # this one: enough that iteration 1's data collection, rescaled, takes twice the 36 s budget
    # below however fast this machine made iteration 0 (unscaled it would fit many times over)
    info = json.loads((out / "run_info.json").read_text())
    info["segments"][0].update(cpu="Fast CPU", cpu_family_model="6/143", cpu_features=["amx_bf16"])
    (out / "run_info.json").write_text(json.dumps(info))
    rows = read_metrics(out / "metrics.csv")
    hours = 0.01
    factor = max(1000, math.ceil(2 * hours * 3600 / budget_module.estimate_collection_seconds(tiny(), rows)))
    step_there = recorded_eval_step_seconds(rows[0])
    monkeypatch.setattr(pace_module, "measure_eval_step_seconds", lambda cfg: factor * step_there)
    capsys.readouterr()
    assert len(run_experiment(tiny(), out, resume=True, hours=hours)) == 1   # refused here
    err = capsys.readouterr().err
    assert "stopped after iteration 0 of 2" in err and f"rescaled by {factor:.2f}" in err
    assert "Fast CPU (family 6/143) [amx_bf16]" in err
    monkeypatch.undo()
    assert len(run_experiment(tiny(), out, resume=True)) == 2


def test_reproduce_guard_rescales_another_seed_and_estimates_a_first_seed(tmp_path, monkeypatch):
    cfg = load_config("obstacles_multi_iter").to_dict()
    seed1 = tmp_path / "obstacles_multi_iter" / "seed1"
    seed1.mkdir(parents=True)
    (seed1 / "config.yaml").write_text(yaml.safe_dump(cfg))
    (seed1 / "run_info.json").write_text(json.dumps({"segments": [other_segment(0, 1, "Slow CPU")]}))
    (seed1 / "metrics.csv").write_text("iteration,eval_return,iter_seconds,wall_seconds,eval_seconds,eval_ep_len\n"
                                       "0,-30,600,600,500,100\n")            # 5 s per evaluation step there
    spec = RunSpec("obstacles_multi_iter", "obstacles_multi_iter", (), 2, str(tmp_path))
    monkeypatch.setattr(pace_module, "measure_eval_step_seconds", lambda cfg: 5.0)   # as fast here
    why = _first_iteration_too_long(spec, 0.1)
    assert why.startswith(f"its iteration 0 took 10.0 min on {seed1} (measured on Slow CPU")
    monkeypatch.setattr(pace_module, "measure_eval_step_seconds", lambda cfg: 0.5)   # 10x faster here
    assert _first_iteration_too_long(spec, 0.1) == ""
    monkeypatch.setattr(pace_module, "measure_eval_step_seconds", lambda cfg: 50.0)  # 10x slower here
    assert _first_iteration_too_long(spec, 1.0).startswith(
        f"its iteration 0 should take 100.0 min here, from {seed1} (measured on Slow CPU [avx2], 1 thread and "
        "rescaled by 10.00")
    # no seed measured: one evaluation step here, times the episode length (100 steps)
    shutil.rmtree(seed1)
    assert _first_iteration_too_long(spec, 1.0).startswith(
        "its iteration 0 should take 83.3 min here (one evaluation step timed on this machine")


def test_the_dry_run_says_what_an_unfinished_run_from_another_machine_should_take_here(tmp_path, monkeypatch,
                                                                                       capsys):
    from mbrl_lib.campaign import reproduce

    cfg = load_config("obstacles_multi_iter").to_dict()
    n = int(cfg["num_iters"])
    run = tmp_path / "obstacles_multi_iter" / "seed1"
    (run / "checkpoints" / "000001").mkdir(parents=True)
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    (run / "run_info.json").write_text(json.dumps({"segments": [other_segment(0, 2, "Slow CPU")]}))
    (run / "metrics.csv").write_text("iteration,eval_return,iter_seconds,wall_seconds,eval_seconds,eval_ep_len\n"
                                     "0,-30,600,600,500,100\n1,-30,600,1200,500,100\n")   # 5 s per step there
    monkeypatch.setattr(pace_module, "measure_eval_step_seconds", lambda cfg: 1.25)      # 4x faster here
    assert reproduce.reproduce(tmp_path, only="obstacles_multi_iter", exact=True, dry_run=True) == 0
    (line,) = capsys.readouterr().out.splitlines()
    hours = (n - 2) * 600 / 3600
    assert line.endswith(f"about {hours:.1f} h at the pace of its last (Slow CPU [avx2], 1 thread), "
                         f"about {hours / 4:.1f} h here (one evaluation step timed here)")
    # a seed not started yet: what the finished one took, and what that should take here
    (run / "metrics.csv").write_text("iteration,eval_return,iter_seconds,wall_seconds,eval_seconds,eval_ep_len\n"
                                     + "".join(f"{i},-30,600,{600 * (i + 1)},500,100\n" for i in range(n)))
    shutil.rmtree(run / "checkpoints")
    info = {"segments": [{**other_segment(0, n, "Slow CPU"), "cpu_family_model": "23/1"}]}
    (run / "run_info.json").write_text(json.dumps(info))
    assert reproduce.reproduce(tmp_path, only="obstacles_multi_iter", exact=True, seeds=(2,), dry_run=True) == 0
    (line,) = capsys.readouterr().out.splitlines()
    assert line.startswith("[missing]") and line.endswith(
        f"# seed1 took {n / 6:.1f} h (Slow CPU (family 23/1) [avx2], 1 thread), about {n / 24:.1f} h here "
        "(one evaluation step timed here)")
