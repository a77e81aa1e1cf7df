"""Configs, the experiment runner, run folders, resume and the CLI, at test-sized budgets."""

import csv
import json
import warnings

import numpy as np
import pytest
import torch
import yaml

from mbrl_lib.algorithms import mpc as mpc_loop
from mbrl_lib.cli import main as mbrl
from mbrl_lib.experiments import ConfigError, load_config, run_experiment, shipped_configs
from mbrl_lib.experiments.run_folder import METRIC_COLUMNS, read_metrics

TINY_MPC = [
    "initial_batch_size=200", "batch_size=40", "num_agent_train_steps_per_iter=5", "hidden_size=16",
    "mpc_num_action_sequences=32", "mpc_horizon=3", "num_eval_trajectories=2", "ep_len=20",
    "num_envs=2", "progress=false", "num_threads=1", "train_batch_size=32",
]


def tiny(name="obstacles_1_iter", extra=()):
    return load_config(name, TINY_MPC + list(extra))


def test_every_shipped_config_loads():
    names = shipped_configs()
    for expected in ["halfcheetah_0_iter", "obstacles_1_iter", "obstacles_multi_iter", "reacher_multi_iter",
                     "reacher_ablation", "halfcheetah_multi_iter", "halfcheetah_cem", "halfcheetah_mbpo",
                     "sac_halfcheetah_clipq"]:
        assert expected in names
    for name in names:
        assert load_config(name).name == name


def test_shipped_configs_carry_the_assignment_numbers():
    c = load_config("halfcheetah_0_iter")
    assert (c.num_layers, c.hidden_size, c.initial_batch_size, c.num_agent_train_steps_per_iter) == (1, 32, 20000, 500)
    c = load_config("obstacles_multi_iter")  # inherits obstacles_1_iter through `base`
    assert (c.num_iters, c.batch_size, c.num_agent_train_steps_per_iter, c.mpc_horizon) == (12, 1000, 20, 10)
    c = load_config("halfcheetah_cem")
    assert (c.num_iters, c.mpc_strategy, c.cem_num_iters, c.cem_num_elites, c.cem_alpha, c.mpc_horizon) == (5, "cem", 4, 5, 1.0, 15)
    c = load_config("reacher_ablation")
    assert (c.batch_size, c.num_iters, c.ensemble_size) == (800, 15, 3)
    c = load_config("halfcheetah_mbpo")
    assert (c.mbpo_rollout_length, c.sac_batch_size, c.sac_updates_per_iter, c.sac_temperature) == (10, 1500, 5000, 0.05)
    assert load_config("halfcheetah_mbpo", ["mbpo_rollout_length=1"]).mbpo_rollout_length == 1


@pytest.mark.parametrize(
    "override, message",
    [
        ("hidden_sise=3", "unknown config key 'hidden_sise'. Did you mean hidden_size"),
        ("mpc_strategy=cme", "mpc_strategy must be 'random' | 'cem'"),
        ("num_iters=1.5", "num_iters must be int"),
        ("num_iters=0", "num_iters must be >= 1"),
        ("cem_alpha=2", r"cem_alpha must be in \[0, 1\]"),
        ("cem_num_elites=5000", "cem_num_elites .* must not exceed"),
        ("propagation=ts1", "needs model_head: gaussian"),
        ("learning_rate=fast", "learning_rate must be float"),
        ("no_equals_sign", "must look like key=value"),
    ],
)
def test_bad_config_values_name_the_key(override, message):
    with pytest.raises(ConfigError, match=message):
        load_config("obstacles_1_iter", [override])


def test_bad_yaml_file_and_unknown_name(tmp_path):
    bad = tmp_path / "bad.yaml"
    bad.write_text("base: obstacles_1_iter\nhorizon: 5\n")
    with pytest.raises(ConfigError, match="bad.yaml: unknown config key 'horizon'"):
        load_config(bad)
    with pytest.raises(ConfigError, match="no config named 'nope'.*obstacles_1_iter"):
        load_config("nope")


def test_cli_bad_key_stops_before_any_work(tmp_path, capsys):
    out = tmp_path / "run"
    assert mbrl(["run", "halfcheetah_0_iter", "--set", "hidden_sise=3", "--out", str(out)]) == 2
    assert "hidden_sise" in capsys.readouterr().err
    assert not out.exists()  # nothing was created


def test_unknown_env_id_stops_before_any_work(tmp_path):
    cfg = tiny(extra=["env_id=mbrl_lib/Nope-v0"])
    with pytest.raises(ValueError, match="not a registered gymnasium id"):
        run_experiment(cfg, tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_mpc_run_folder_contents(tmp_path):
    rows = run_experiment(tiny(extra=["num_iters=2"]), tmp_path / "run")
    run = tmp_path / "run"
    for name in ["config.yaml", "metrics.csv", "model_loss.csv", "run_info.json", "checkpoints/000001/state.pt",
                 "checkpoints/000001/buffer.npz", "checkpoints/000001/MANIFEST.json",
                 "checkpoints/000000/state.pt", "plots/eval_return.png", "plots/model_loss.png"]:
        assert (run / name).exists(), name
    assert list((run / "tb").glob("events.out.tfevents*"))
    metrics = read_metrics(run / "metrics.csv")
    assert [int(r["iteration"]) for r in metrics] == [0, 1]
    assert set(METRIC_COLUMNS) <= set(metrics[0])
    assert metrics[0]["env_steps"] == 200 and metrics[1]["env_steps"] >= 240  # whole episodes
    assert np.isfinite(rows[-1]["eval_return"]) and rows[-1]["eval_return"] <= 0
    with (run / "model_loss.csv").open() as f:
        assert len(list(csv.DictReader(f))) == 10  # 5 steps x 2 iterations
    stored = yaml.safe_load((run / "config.yaml").read_text())
    assert stored["hidden_size"] == 16 and stored["num_iters"] == 2


def test_a_run_without_plots_or_log_is_the_same_run_with_no_pngs_and_no_lines(tmp_path, capsys):
    # plots=False, log=False (the notebooks' book-scale runs) skip redrawing plots/*.png and the
    # per-iteration line, and nothing else
    with_plots = run_experiment(tiny(extra=["num_iters=2"]), tmp_path / "with")
    assert capsys.readouterr().out.count("] iter ") == 2
    without = run_experiment(tiny(extra=["num_iters=2"]), tmp_path / "without", plots=False, log=False)
    assert "] iter " not in capsys.readouterr().out
    assert not (tmp_path / "without" / "plots").exists() or not any((tmp_path / "without" / "plots").iterdir())
    assert (tmp_path / "with" / "plots" / "eval_return.png").exists()
    keep = [k for k in with_plots[0] if "seconds" not in k]
    assert [{k: r[k] for k in keep} for r in without] == [{k: r[k] for k in keep} for r in with_plots]
    assert (tmp_path / "without" / "checkpoints" / "000001" / "state.pt").exists()


def test_run_refuses_to_overwrite(tmp_path):
    run_experiment(tiny(), tmp_path / "run")
    with pytest.raises(FileExistsError, match="--resume"):
        run_experiment(tiny(), tmp_path / "run")


def test_interrupted_run_resumes_to_the_same_result(tmp_path, monkeypatch):
    cfg = tiny(extra=["num_iters=3"])
    full = run_experiment(cfg, tmp_path / "full")

    real_evaluate = mpc_loop.evaluate

    def interrupt_in_iteration_2(cfg_, policy, iteration, progress):
        if iteration == 2:
            raise KeyboardInterrupt
        return real_evaluate(cfg_, policy, iteration, progress)

    monkeypatch.setattr(mpc_loop, "evaluate", interrupt_in_iteration_2)
    with pytest.raises(KeyboardInterrupt):
        run_experiment(cfg, tmp_path / "cut")
    assert [int(r["iteration"]) for r in read_metrics(tmp_path / "cut" / "metrics.csv")] == [0, 1]
    monkeypatch.setattr(mpc_loop, "evaluate", real_evaluate)
    resumed = run_experiment(cfg, tmp_path / "cut", resume=True)
    assert len(resumed) == 3
    for a, b in zip(full, resumed, strict=True):
        for key in ("env_steps", "dynamics_loss", "eval_return", "buffer_size"):
            assert a[key] == pytest.approx(b[key], rel=1e-5, abs=1e-6), key


def test_resume_refuses_a_changed_config(tmp_path):
    run_experiment(tiny(), tmp_path / "run")
    with pytest.raises(ValueError, match="differs from the one the run started with .*mpc_horizon.*fresh folder"):
        run_experiment(tiny(extra=["mpc_horizon=4"]), tmp_path / "run", resume=True)


def test_same_seed_same_result(tmp_path):
    a = run_experiment(tiny(), tmp_path / "a")
    b = run_experiment(tiny(), tmp_path / "b")
    c = run_experiment(tiny(extra=["seed=2"]), tmp_path / "c")
    assert a[0]["eval_return"] == b[0]["eval_return"] and a[0]["dynamics_loss"] == b[0]["dynamics_loss"]
    assert a[0]["dynamics_loss"] != c[0]["dynamics_loss"]


@pytest.mark.parametrize("native", [True, False])
def test_cem_and_bf16_planning_run(tmp_path, monkeypatch, native):
    # bf16 planning runs where bf16 is native; elsewhere it is refused before any work, with
    # a message naming the CPU and both ways out, unless forced (then it warns and runs).
    import mbrl_lib.algorithms.mpc as mpc_loop
    import mbrl_lib.hardware as hardware

    monkeypatch.setattr(mpc_loop, "native_bf16_matmul", lambda device="cpu": native)
    monkeypatch.setattr(hardware, "native_bf16_matmul", lambda device="cpu": native)
    cfg = tiny(extra=["mpc_strategy=cem", "cem_num_iters=2", "planning_dtype=bfloat16"])
    if not native:
        with pytest.raises(ConfigError, match="allow_slow_bfloat16=true") as err:
            run_experiment(cfg, tmp_path / "refused")
        assert "planning_dtype=float32" in str(err.value)
        assert not (tmp_path / "refused").exists()  # refused before any work
        cfg = tiny(extra=["mpc_strategy=cem", "cem_num_iters=2", "planning_dtype=bfloat16",
                          "allow_slow_bfloat16=true"])
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        rows = run_experiment(cfg, tmp_path / "run")
    assert np.isfinite(rows[0]["eval_return"])
    slow = [w for w in caught if "planning_dtype=float32" in str(w.message)]
    assert len(slow) == (0 if native else 1)
    info = json.loads((tmp_path / "run" / "run_info.json").read_text())
    planning = info["planning"]
    assert planning["planner"] == "cem" and planning["candidates_per_decision"] == cfg.mpc_num_action_sequences * 2
    assert planning["member_steps_per_decision"] == (
        planning["candidates_per_decision"] * cfg.ensemble_size * cfg.mpc_horizon)


def test_int8_and_auto_planning_run_and_record_their_dtype(tmp_path, monkeypatch):
    # int8 runs on CPU and says so in run_info; auto times the candidates on the run's own
    # planning call and records the choice and the timings; with bf16 not native, auto never
    # picks bf16
    import mbrl_lib.algorithms.planning_kernels as kernels

    monkeypatch.setattr(kernels, "native_bf16_matmul", lambda device="cpu": False)
    rows = run_experiment(tiny(extra=["planning_dtype=int8"]), tmp_path / "int8")
    assert np.isfinite(rows[0]["eval_return"])
    int8_planning = json.loads((tmp_path / "int8" / "run_info.json").read_text())["planning"]
    assert (int8_planning["dtype"], int8_planning["cpu_gemm"]) == ("int8", "int8")
    assert int8_planning["kernels"]["how"] == "rule"
    run_experiment(tiny(extra=["planning_dtype=auto"]), tmp_path / "auto")
    planning = json.loads((tmp_path / "auto" / "run_info.json").read_text())["planning"]
    timings = planning["kernels"]["timings_ms"]
    # planning_kernels: rule fixes the float32 kernels, so float32 is timed once, beside int8
    from mbrl_lib.hardware import cpu_gemm_backend

    assert set(timings) == {cpu_gemm_backend(), "int8"} and all(t > 0 for t in timings.values())
    assert planning["kernels"]["how"] == "timed"
    assert planning["kernels"]["chosen"] == min(timings, key=timings.get)
    assert planning["dtype"] == ("int8" if planning["kernels"]["chosen"] == "int8" else "float32")
    # each segment keeps its own choice, and the report lists every dtype a run planned in
    from mbrl_lib.campaign.summaries import _planning_dtypes

    info = json.loads((tmp_path / "auto" / "run_info.json").read_text())
    assert [s["planning_dtype"] for s in info["segments"]] == [planning["dtype"]]
    assert info["segments"][0]["cpu_gemm"] == ("int8" if planning["dtype"] == "int8" else cpu_gemm_backend())
    other = "float32" if planning["dtype"] == "int8" else "int8"
    info["segments"].append({**info["segments"][0], "planning_dtype": other})
    (tmp_path / "auto" / "run_info.json").write_text(json.dumps(info))
    assert _planning_dtypes(tmp_path / "auto", {"planning_dtype": "auto"}) == {"float32", "int8"}
    assert _planning_dtypes(tmp_path / "auto", {"planning_dtype": "float32"}) == {"float32"}


def test_kernel_choice_restores_the_model_and_int8_refused_off_cpu():
    cfg = tiny(extra=["planning_dtype=auto", "planning_kernels=auto"])
    task = mpc_loop.get_task(cfg.env_id)
    model = mpc_loop.build_model(cfg, task.obs_dim, task.act_dim, torch.device("cpu"))
    model.set_inference_dtype(torch.float32)
    backend = model.inference_backend
    choice = mpc_loop.kernel_choice(cfg, model, task, rounds=2)
    # the plain reference path, both fused float32 kernels, int8, and bf16 exactly where it is
    # native (AMX or AVX512-BF16); the fastest wins
    native = mpc_loop.native_bf16_matmul()
    onednn = ["onednn"] if torch.backends.mkldnn.is_available() else []
    assert set(choice.timings_ms) == {"reference", "bmm", *onednn, "int8", *(["bfloat16"] if native else [])}
    assert choice.name == min(choice.timings_ms, key=choice.timings_ms.get)
    assert (model.inference_dtype, model.inference_backend) == (torch.float32, backend)
    from mbrl_lib.experiments.preflight import check_planning_dtype

    with pytest.raises(ConfigError, match="planning_dtype=int8 runs on CPU only"):
        check_planning_dtype(tiny(extra=["planning_dtype=int8"]), torch.device("cuda"))
    check_planning_dtype(tiny(extra=["planning_dtype=int8"]), torch.device("cpu"))


def test_planning_cost_of_the_assignments_cheetah_decision():
    # The planning issue's count: 1000 candidates x 15 steps x 3 members of a 27-250-250-21
    # network is 6.7 GFLOP per random-shooting decision (10 episodes in one call: 10 decisions).
    from mbrl_lib.algorithms.model_fit import build_model
    from mbrl_lib.algorithms.mpc import planning_cost
    from mbrl_lib.envs import get_task

    cfg = load_config("halfcheetah_multi_iter")
    task = get_task(cfg.env_id)
    model = build_model(cfg, task.obs_dim, task.act_dim, torch.device("cpu"))
    cost = planning_cost(cfg, model, task)
    assert cost["model_flops_per_member_step"] == 2 * (27 * 250 + 250 * 250 + 250 * 21)
    assert cost["member_steps_per_decision"] == 1000 * 15 * 3
    assert abs(cost["model_gflop_per_decision"] - 6.7) < 0.05


def test_hardware_report_is_consistent():
    from mbrl_lib.hardware import MATMUL_FLAGS, cpu_features, cpu_model, native_bf16_matmul

    feats = cpu_features()
    assert set(feats) <= set(MATMUL_FLAGS) and cpu_model()
    assert native_bf16_matmul() == ("amx_bf16" in feats or "avx512_bf16" in feats)
    assert native_bf16_matmul("cuda:0")


def test_mbpo_loop_runs_and_resumes(tmp_path):
    cfg = load_config("halfcheetah_mbpo", [
        "num_iters=2", "initial_batch_size=100", "batch_size=50", "sac_updates_per_iter=20", "sac_batch_size=32",
        "num_agent_train_steps_per_iter=5", "num_eval_trajectories=1", "ep_len=25", "num_envs=2",
        "hidden_size=16", "sac_hidden_size=16", "progress=false", "num_threads=1", "mbpo_rollout_length=3",
    ])
    rows = run_experiment(cfg, tmp_path / "run")
    assert [r["iteration"] for r in rows] == [0, 1]
    # every update branched one rollout of length 3 (cheetah never terminates)
    assert rows[-1]["model_buffer_size"] == 2 * 20 * 3
    assert np.isfinite(rows[-1]["eval_return"])
    assert run_experiment(cfg, tmp_path / "run", resume=True) == rows  # nothing left to do


def test_cli_run_plot_and_resume(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["run", "obstacles_1_iter", "--out", str(out)] + sum((["--set", o] for o in TINY_MPC), [])
    assert mbrl(args) == 0
    assert "final iteration 0" in capsys.readouterr().out
    assert mbrl(["run", "--resume", str(out)]) == 0
    assert "already" in capsys.readouterr().out
    info = json.loads((out / "run_info.json").read_text())
    assert info["command"].startswith("mbrl run obstacles_1_iter --out")
    assert info["commands"][1] == f"mbrl run --resume {out}"
    for key in ("mbrl_lib", "git_commit", "git_dirty", "torch", "mujoco", "device", "torch_threads",
                "wall_seconds"):
        assert key in info, key
    assert len(info["code_versions"]) == 2        # the run and its resume
    png = tmp_path / "curves.png"
    assert mbrl(["plot", str(out), str(out), "--output", str(png)]) == 0 and png.stat().st_size > 1000
    assert mbrl(["plot", str(out), "--metric", "model_loss", "--output", str(png)]) == 0
    assert mbrl(["plot", str(tmp_path / "missing"), "--output", str(png)]) == 2


def test_run_info_records_the_code_version_of_the_start(tmp_path, monkeypatch):
    # A run records the commit it STARTED from: commits made while it runs do not count.
    from mbrl_lib.experiments import git_provenance, runner

    monkeypatch.setattr(runner, "code_version", lambda: {"git_commit": "at-start", "git_dirty": True})
    monkeypatch.setattr(git_provenance, "_git_commit", lambda: "at-end")
    out = tmp_path / "run"
    assert mbrl(["run", "obstacles_1_iter", "--out", str(out)] + sum((["--set", o] for o in TINY_MPC), [])) == 0
    info = json.loads((out / "run_info.json").read_text())
    assert info["git_commit"] == "at-start" and info["git_dirty"] is True


def test_the_pets_diagnosis_changes_the_planner_only(tmp_path):
    """Each one-iteration run of PETS_DIAGNOSIS plans from the same random data and the same
    first model as the run it is compared with (same seed): its iteration-0 collection return and
    model loss equal those of its parent config, and only what the planner does differs."""
    from mbrl_lib.campaign.reproduce import PETS_DIAGNOSIS

    assert len(PETS_DIAGNOSIS) == 3
    # the search sizes of the experiments, not TINY_MPC's, decide how many sequences are planned
    tiny_budget = [o for o in TINY_MPC if not o.startswith("mpc_num_action_sequences=")]
    rows, costs = {}, {}
    for exp in PETS_DIAGNOSIS:
        for label, overrides in ((exp.config, ["num_iters=1", "num_eval_trajectories=3"]), (exp.label, exp.overrides)):
            if label in rows:
                continue
            cfg = load_config(exp.config, list(overrides) + tiny_budget + ["mpc_horizon=2", "ep_len=10"], seed=1)
            rows[label] = run_experiment(cfg, tmp_path / label)
            costs[label] = json.loads((tmp_path / label / "run_info.json").read_text())["planning"]
        parent, child = rows[exp.config], rows[exp.label]
        assert len(child) == 1 and child[0]["eval_ep_len"] == 10
        assert child[0]["train_return"] == parent[0]["train_return"], exp.label    # same random data
        assert child[0]["dynamics_loss"] == parent[0]["dynamics_loss"], exp.label  # same first model
        assert child[0]["eval_return"] != parent[0]["eval_return"], exp.label      # another planner
    pets, means = costs["halfcheetah_pets"], costs["halfcheetah_pets-iter0-member_means"]
    assert means["rollouts_per_candidate"] == pets["rollouts_per_candidate"] == 5   # 5 members' means, 5 particles
    assert (means["propagation"], pets["propagation"]) == ("expectation", "tsinf")
    assert means["model_head"] == pets["model_head"] == "gaussian"
    assert costs["halfcheetah_cem-iter0-pets_search"]["propagation"] == "expectation"
    assert means["model_gflop_per_decision"] == pets["model_gflop_per_decision"]
    assert costs["halfcheetah_pets-iter0-member_means-cem4_search"]["candidates_per_decision"] == 1000 * 4
    assert costs["halfcheetah_cem-iter0-pets_search"]["candidates_per_decision"] == 200 * 4
