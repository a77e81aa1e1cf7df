"""The planning-kernel choice of a run (mbrl_lib.algorithms.planning_kernels): made once, by
timing the run's own planning call, recorded in run_info.json, kept on resume (marked
inherited, with the same actions as a run that never stopped), and overridden by
MBRL_CPU_GEMM and by a fixed planning_dtype."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import mbrl_lib.algorithms.mpc as mpc_loop
import mbrl_lib.algorithms.planning_kernels as planning_kernels
from mbrl_lib.experiments import load_config, run_experiment
from mbrl_lib.models import DynamicsModel

TINY = ["initial_batch_size=200", "batch_size=100", "num_envs=2", "num_eval_trajectories=2", "ep_len=15",
        "mpc_num_action_sequences=16", "mpc_horizon=3", "num_agent_train_steps_per_iter=5",
        "train_batch_size=32", "hidden_size=16", "ensemble_size=2", "progress=false", "num_threads=1",
        "planning_kernels=auto"]


def tiny(num_iters: int = 2, extra=()):
    return load_config("obstacles_multi_iter", overrides=[*TINY, f"num_iters={num_iters}", *extra], seed=3)


def first_segment(cfg, out, monkeypatch) -> None:
    """Run ``cfg`` into ``out`` and stop it (as Ctrl-C would) in iteration 1's evaluation."""
    real_evaluate = mpc_loop.evaluate

    def stop_in_iteration_1(cfg_, policy, iteration, progress):
        if iteration == 1:
            raise KeyboardInterrupt
        return real_evaluate(cfg_, policy, iteration, progress)

    monkeypatch.setattr(mpc_loop, "evaluate", stop_in_iteration_1)
    with pytest.raises(KeyboardInterrupt):
        run_experiment(cfg, out)
    monkeypatch.setattr(mpc_loop, "evaluate", real_evaluate)


@pytest.fixture
def timed(monkeypatch):
    """Counts the choices that timed something (and lets them time for real)."""
    calls = []
    real = planning_kernels.time_planning_calls

    def counting(*args, **kwargs):
        calls.append(args[2])          # the candidate pairs
        return real(*args, **kwargs)

    monkeypatch.setattr(planning_kernels, "time_planning_calls", counting)
    return calls


def test_reference_backend_predicts_what_the_fused_paths_predict():
    model = DynamicsModel(4, 2, ensemble_size=3, hidden_sizes=(16, 16), seed=0)
    g = torch.Generator().manual_seed(0)
    obs, act = torch.randn(3, 50, 4, generator=g), torch.randn(3, 50, 2, generator=g)
    fused = model.predict_members(obs, act)
    model.inference_backend = "reference"
    assert model.inference_kernels() == "reference"
    torch.testing.assert_close(model.predict_members(obs, act), fused, rtol=1e-5, atol=1e-5)
    with pytest.raises(ValueError, match="'bmm', 'onednn' or 'reference'"):
        model.inference_backend = "fast"


def test_choice_is_made_once_recorded_and_kept_on_resume(tmp_path, timed, monkeypatch):
    out = tmp_path / "run"
    cfg = tiny()
    first_segment(cfg, out, monkeypatch)                         # iteration 0 of 2, then stopped
    assert len(timed) == 1                                       # timed once, when the model was built
    names = {planning_kernels.candidate_name(*p) for p in timed[0]}
    assert {"reference", "bmm"} <= names                         # the plain path is a candidate
    info = json.loads((out / "run_info.json").read_text())
    first = info["planning"]["kernels"]
    assert first["how"] == "timed" and set(first["timings_ms"]) == names
    assert first["chosen"] == min(first["timings_ms"], key=first["timings_ms"].get)
    assert first["cpu"] == planning_kernels.this_cpu()

    # the second segment continues the run with the first one's choice, timing nothing
    rows = run_experiment(cfg, out, resume=True)
    assert len(timed) == 1
    info = json.loads((out / "run_info.json").read_text())
    kept = info["planning"]["kernels"]
    assert kept["how"] == "inherited"
    assert (kept["backend"], kept["dtype"], kept["timings_ms"]) == (first["backend"], first["dtype"], first["timings_ms"])
    assert [s.get("kernels") for s in info["segments"]] == ["timed", "inherited"]

    # the same seed plans the same actions: an uninterrupted run with the same choice gets the
    # same metrics (the choice is forced here, so that timing noise cannot pick another path)
    straight = tmp_path / "straight"
    env = {"MBRL_CPU_GEMM": first["backend"]} if first["backend"] in ("bmm", "onednn") else {}
    with pytest.MonkeyPatch.context() as mp:
        for k, v in env.items():
            mp.setenv(k, v)
        if first["backend"] == "reference":
            mp.setattr(planning_kernels, "candidates", lambda *a: ([("reference", "float32")], ["test"]))
        again = run_experiment(cfg, straight)
    assert len(rows) == len(again) == 2
    for a, b in zip(rows, again, strict=True):
        for key in ("dynamics_loss", "eval_return", "buffer_size"):
            assert a[key] == pytest.approx(b[key], rel=1e-5, abs=1e-6), key


def test_a_resume_on_another_cpu_keeps_the_choice_and_says_so(tmp_path, timed, monkeypatch):
    out = tmp_path / "run"
    first_segment(tiny(), out, monkeypatch)
    first = json.loads((out / "run_info.json").read_text())["planning"]["kernels"]
    monkeypatch.setattr(planning_kernels, "this_cpu", lambda: "Another CPU (family/model 99/9)")
    run_experiment(tiny(), out, resume=True)
    kept = json.loads((out / "run_info.json").read_text())["planning"]["kernels"]
    assert len(timed) == 1
    assert kept["how"] == "inherited" and kept["cpu"] == first["cpu"] != planning_kernels.this_cpu()
    assert kept["chosen"] == first["chosen"]


def test_the_environment_variable_and_a_fixed_dtype_override_the_choice(tmp_path, timed, monkeypatch):
    monkeypatch.setenv("MBRL_CPU_GEMM", "bmm")
    out = tmp_path / "forced"
    run_experiment(tiny(num_iters=1), out)                       # float32, kernels forced: nothing to time
    kernels = json.loads((out / "run_info.json").read_text())["planning"]["kernels"]
    assert timed == [] and (kernels["backend"], kernels["dtype"], kernels["how"]) == ("bmm", "float32", "rule")
    assert "MBRL_CPU_GEMM=bmm" in kernels["fixed"] and "planning_dtype=float32" in kernels["fixed"]
    # with the dtype left to choose, only the dtypes are timed, the float32 kernels stay forced
    monkeypatch.setattr(planning_kernels, "native_bf16_matmul", lambda device="cpu": False)
    run_experiment(tiny(num_iters=1, extra=["planning_dtype=auto"]), tmp_path / "dtype")
    assert [sorted(planning_kernels.candidate_name(*p) for p in pairs) for pairs in timed] == [["bmm", "int8"]]


def test_rule_kernels_are_the_default_and_time_nothing(tmp_path, timed):
    cfg = load_config("obstacles_multi_iter", overrides=[*TINY[:-1], "num_iters=1"], seed=3)
    assert cfg.planning_kernels == "rule"
    run_experiment(cfg, tmp_path / "rule")
    kernels = json.loads((tmp_path / "rule" / "run_info.json").read_text())["planning"]["kernels"]
    from mbrl_lib.hardware import cpu_gemm_backend

    assert timed == [] and (kernels["backend"], kernels["how"]) == (cpu_gemm_backend(), "rule")


def test_timing_leaves_the_model_and_the_run_streams_alone():
    # The timed policies plan with generators of their own (the run's streams are derived
    # from its seed, never from a global state), the weights are not touched, and the model's
    # dtype and kernels are restored.
    cfg = tiny(num_iters=1)
    task = mpc_loop.get_task(cfg.env_id)
    model = mpc_loop.build_model(cfg, task.obs_dim, task.act_dim, torch.device("cpu"))
    before = [p.detach().clone() for p in model.parameters()]
    backend = model.inference_backend
    np.random.seed(123)
    expected = np.random.rand(3)
    np.random.seed(123)
    choice = mpc_loop.kernel_choice(cfg, model, task, rounds=1)
    assert np.array_equal(np.random.rand(3), expected)
    assert all(torch.equal(a, b) for a, b in zip(before, model.parameters(), strict=True))
    assert choice.how == "timed" and (model.inference_dtype, model.inference_backend) == (torch.float32, backend)
