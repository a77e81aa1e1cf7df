"""Nothing lost, nothing silent: kills at any point, divergence, bad numbers, clear CLI errors."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap

import numpy as np
import pytest
import torch
import yaml

from mbrl_lib.cli import main as mbrl
from mbrl_lib.errors import NumericalError
from mbrl_lib.experiments import ConfigError, load_config, run_experiment
from mbrl_lib.experiments.run_folder import read_metrics
from mbrl_lib.planning import CEM, RandomShooting

TINY_MPC = [
    "initial_batch_size=200", "batch_size=40", "num_agent_train_steps_per_iter=5", "hidden_size=16",
    "mpc_num_action_sequences=32", "mpc_horizon=3", "num_eval_trajectories=2", "ep_len=20",
    "num_envs=2", "progress=false", "num_threads=1", "train_batch_size=32", "num_iters=3",
]
TINY_MBPO = [
    "num_iters=3", "initial_batch_size=100", "batch_size=50", "sac_updates_per_iter=20", "sac_batch_size=32",
    "num_agent_train_steps_per_iter=5", "num_eval_trajectories=1", "ep_len=25", "num_envs=2",
    "hidden_size=16", "sac_hidden_size=16", "progress=false", "num_threads=1", "mbpo_rollout_length=3",
]
SETUPS = {"mpc": ("obstacles_1_iter", TINY_MPC), "mbpo": ("halfcheetah_mbpo", TINY_MBPO)}
KEYS = ("env_steps", "dynamics_loss", "eval_return", "buffer_size")

# A driver that runs `mbrl run` and SIGKILLs itself at one point of iteration 1 (the library has
# no test hooks: the driver wraps library functions from outside).
DRIVER = textwrap.dedent('''
    import os, signal, sys
    point = sys.argv[1]
    import numpy as np, torch
    from mbrl_lib.algorithms import mbpo as mbpo_loop, mpc as mpc_loop
    from mbrl_lib.experiments import run_folder
    from mbrl_lib.models import DynamicsModel
    from mbrl_lib.agents.sac import SACAgent

    def die():
        os.kill(os.getpid(), signal.SIGKILL)

    def after_iterations(n, fn):
        # call fn (which kills) once the run has finished n iterations
        def wrap(original):
            def inner(*a, **k):
                if len([p for p in os.listdir(sys.argv[2] + "/checkpoints") if p.isdigit()] if os.path.isdir(sys.argv[2] + "/checkpoints") else []) >= n:
                    fn(*a, **k)
                return original(*a, **k)
            return inner
        return wrap

    if point == "collect":
        mpc_loop.collect_episodes = after_iterations(1, lambda *a, **k: die())(mpc_loop.collect_episodes)
        mbpo_loop.collect_episodes = after_iterations(1, lambda *a, **k: die())(mbpo_loop.collect_episodes)
    elif point == "train":
        DynamicsModel.train_steps = after_iterations(1, lambda *a, **k: die())(DynamicsModel.train_steps)
        SACAgent.update = after_iterations(1, lambda *a, **k: die())(SACAgent.update)
    elif point == "evaluate":
        for mod in (mpc_loop, mbpo_loop):
            mod.evaluate = after_iterations(1, lambda *a, **k: die())(mod.evaluate)
    elif point == "inside_checkpoint_write":
        # state.pt is serialized in memory, then written with Path.write_bytes
        real_write_bytes = run_folder.Path.write_bytes
        def half_written(path, data):
            if "000001" in str(path) and path.name == "state.pt":
                with open(path, "wb") as out:
                    out.write(bytes(data)[: len(data) // 2])
                die()
            return real_write_bytes(path, data)
        run_folder.Path.write_bytes = half_written
    elif point == "before_publish":
        real_rename = os.rename
        def killed_rename(src, dst):
            if str(dst).endswith("000001"):
                die()
            return real_rename(src, dst)
        run_folder.os.rename = killed_rename
    elif point == "after_publish":
        real_write = run_folder.RunFolder.write_metrics
        def write(self, rows):
            if len(rows) == 2:
                die()
            return real_write(self, rows)
        run_folder.RunFolder.write_metrics = write
    from mbrl_lib.cli import main
    sys.exit(main(sys.argv[3:]))
''')


def _mbrl_subprocess(args, point, out, tmp_path):
    driver = tmp_path / "driver.py"
    driver.write_text(DRIVER)
    env = {**os.environ, "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
    return subprocess.run([sys.executable, str(driver), point, str(out), *args], env=env,
                          capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    out = {}
    for name, (config, overrides) in SETUPS.items():
        folder = tmp_path_factory.mktemp(name) / "run"
        run_experiment(load_config(config, overrides), folder)
        out[name] = read_metrics(folder / "metrics.csv")
    return out


@pytest.mark.slow  # real processes, several seconds: make test runs it, make test-fast does not
@pytest.mark.parametrize("algorithm, point", [
    ("mpc", "collect"), ("mpc", "train"), ("mpc", "inside_checkpoint_write"), ("mpc", "before_publish"),
    ("mpc", "after_publish"), ("mbpo", "train"), ("mbpo", "inside_checkpoint_write"),
])
def test_sigkill_anywhere_then_resume_gives_the_uninterrupted_run(algorithm, point, tmp_path, uninterrupted):
    config, overrides = SETUPS[algorithm]
    out = tmp_path / "run"
    args = ["run", config, "--out", str(out)] + sum((["--set", o] for o in overrides), [])
    killed = _mbrl_subprocess(args, point, out, tmp_path)
    assert killed.returncode == -9, killed.stderr[-2000:]         # it really was killed
    resumed = subprocess.run([sys.executable, "-m", "mbrl_lib.cli", "run", "--resume", str(out)],
                             capture_output=True, text=True, timeout=300,
                             env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert resumed.returncode == 0, resumed.stderr[-2000:]
    got = read_metrics(out / "metrics.csv")
    assert len(got) == len(uninterrupted[algorithm])
    for a, b in zip(got, uninterrupted[algorithm], strict=True):
        for key in KEYS:
            if not (np.isnan(a[key]) and np.isnan(b[key])):
                assert a[key] == pytest.approx(b[key], rel=1e-6, abs=1e-7), (point, key)
    info = json.loads((out / "run_info.json").read_text())
    assert info["command"].startswith(f"mbrl run {config}") and len(info["segments"]) == 2
    assert info["segments"][0]["stopped"] == "running"                # the kill left no word
    assert info["segments"][1]["stopped"] == "finished"
    assert not list((out / "checkpoints").glob(".tmp-*"))


# ------------------------------------------------------------------------ divergence


def test_a_diverging_model_stops_the_run_with_what_to_try(tmp_path, capsys):
    out = tmp_path / "run"
    args = ["run", "obstacles_1_iter", "--out", str(out)] + sum(
        (["--set", o] for o in TINY_MPC + ["learning_rate=1e6", "num_agent_train_steps_per_iter=200"]), [])
    assert mbrl(args) == 3
    err = capsys.readouterr().err
    assert "iteration 0" in err and "dynamics training diverged at step" in err and "learning_rate" in err
    info = json.loads((out / "run_info.json").read_text())
    assert info["segments"][-1]["stopped"] == "diverged"
    assert not (out / "metrics.csv").exists()           # no iteration was recorded with NaN weights


def test_training_refuses_a_non_finite_loss_before_stepping():
    from mbrl_lib.models import DynamicsModel

    m = DynamicsModel(2, 1, ensemble_size=2, hidden_sizes=(8,), learning_rate=1e-3)
    rng = np.random.default_rng(0)
    data = {"obs": rng.normal(size=(64, 2)), "act": rng.normal(size=(64, 1)), "next_obs": rng.normal(size=(64, 2))}
    m.update_normalizer(data["obs"], data["act"], data["next_obs"])
    m.train_steps(data, num_steps=3, batch_size=64, generator=0)
    with torch.no_grad():
        next(m.ensemble.parameters()).view(-1)[0] = torch.inf   # as after an exploding step
    before = [p.detach().clone() for p in m.ensemble.parameters()]
    with pytest.raises(NumericalError, match="dynamics training diverged at step 1 of 10"):
        m.train_steps(data, num_steps=10, batch_size=64, generator=0)
    for a, b in zip(before, m.ensemble.parameters(), strict=True):
        assert torch.equal(a, b)          # the step with the non-finite loss was not taken


@pytest.mark.parametrize("planner", ["rs", "cem"])
def test_non_finite_candidates_are_counted_never_chosen_and_all_of_them_is_an_error(planner):
    def make():
        common = dict(num_sequences=64, horizon=2, act_low=[-1.0], act_high=[1.0], seed=0)
        return RandomShooting(**common) if planner == "rs" else CEM(num_iters=2, num_elites=4, alpha=1.0, **common)

    def objective(start, seqs):       # the best candidates (a near 1) are the ones that diverge
        score = -(seqs[..., 0, 0] - 1.0) ** 2
        return torch.where(seqs[..., 0, 0] > 0.5, torch.nan, score)

    p = make()
    act = p.plan(torch.zeros(2, 1), objective)
    assert (act <= 0.5).all() and p.last_nonfinite > 0 and p.total_nonfinite == p.last_nonfinite
    first = p.last_nonfinite
    p.plan(torch.zeros(2, 1), objective)
    assert p.total_nonfinite >= first + 1
    # idle episodes score -inf by design and are not counted
    q = make()
    q.plan(torch.zeros(2, 1), lambda s, a: -(a[..., 0, 0] ** 2), active=torch.tensor([True, False]))
    assert q.last_nonfinite == 0
    with pytest.raises(NumericalError, match="every one of the 64 candidate returns of episode"):
        make().plan(torch.zeros(2, 1), lambda s, a: torch.full(a.shape[:2], torch.nan))


def test_branched_states_that_diverge_never_reach_the_agent_buffer():
    from mbrl_lib.agents.mbpo import branch_rollouts

    class Model:
        ensemble_size, obs_dim, act_dim, dtype, device = 1, 2, 1, torch.float32, None

        def predict_members(self, obs, act, sample=False, generator=None):
            nxt = obs + 1.0
            nxt[:, 0, 0] = torch.where(obs[:, 0, 0] > 1.5, torch.nan, nxt[:, 0, 0])   # rows that went far diverge
            return nxt

    class Task:
        def reward(self, obs, act, next_obs):
            return next_obs[..., 0]

        def terminated(self, obs, act, next_obs):
            return torch.zeros(next_obs.shape[:-1], dtype=torch.bool)

    start = torch.tensor([[0.0, 0.0], [1.0, 0.0]])
    report: dict[str, int] = {}
    out = branch_rollouts(Model(), Task(), lambda o: torch.zeros(o.shape[0], 1), start, 3, report=report)
    assert torch.isfinite(out["next_obs"]).all() and torch.isfinite(out["rew"]).all()
    assert report["nonfinite_dropped"] >= 1


# ----------------------------------------------------------------------- numbers, configs


@pytest.mark.parametrize("text, key, expected", [
    ("learning_rate=1e-4", "learning_rate", 1e-4), ("learning_rate=1.0e6", "learning_rate", 1e6),
    ("initial_batch_size=5e3", "initial_batch_size", 5000), ("sac_learning_rate=3E-4", "sac_learning_rate", 3e-4),
])
def test_every_float_spelling_is_a_number(text, key, expected):
    value = getattr(load_config("obstacles_1_iter", [text]), key)
    assert value == expected and type(value) is type(expected)


@pytest.mark.parametrize("text, message", [
    ("learning_rate=.inf", "learning_rate must be a finite number"),
    ("learning_rate=nan", "learning_rate must be a finite number"),
    ("num_iters=1.5e0", "num_iters must be int"),
])
def test_non_finite_and_non_integral_numbers_are_refused(text, message):
    with pytest.raises(ConfigError, match=message):
        load_config("obstacles_1_iter", [text])


def test_yaml_numbers_and_relative_base(tmp_path, monkeypatch):
    (tmp_path / "configs").mkdir()
    (tmp_path / "configs" / "mine.yaml").write_text("base: obstacles_1_iter\nlearning_rate: 3e-4\nbatch_size: 2e3\n")
    (tmp_path / "configs" / "child.yaml").write_text("base: mine.yaml\nseed: 7\n")
    monkeypatch.chdir(tmp_path)                      # elsewhere than the config files
    cfg = load_config(tmp_path / "configs" / "child.yaml")
    assert (cfg.learning_rate, cfg.batch_size, cfg.seed) == (3e-4, 2000, 7)


# -------------------------------------------------------------------------------- CLI


def test_cli_errors_are_one_line_bugs_are_tracebacks(tmp_path, capsys, monkeypatch):
    out = tmp_path / "run"
    assert mbrl(["run", "obstacles_1_iter", "--out", str(out), "--set", "learning_rate=.inf"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "finite" in err and not out.exists()
    assert mbrl(["run", "--resume", str(out), "--out", str(tmp_path / "x")]) == 2
    assert "beside --resume" in capsys.readouterr().err
    from mbrl_lib.experiments import runner

    def bug(*args, **kwargs):
        raise ZeroDivisionError("a real bug")

    monkeypatch.setattr(runner, "run_experiment", bug)
    with pytest.raises(ZeroDivisionError):
        mbrl(["run", "obstacles_1_iter", "--out", str(out)])

    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runner, "run_experiment", interrupted)
    assert mbrl(["run", "obstacles_1_iter", "--out", str(out)]) == 130
    assert f"mbrl run --resume {out}" in capsys.readouterr().err


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
def test_cuda_without_a_gpu_is_a_config_error(tmp_path, capsys):
    assert mbrl(["run", "obstacles_1_iter", "--out", str(tmp_path / "r"), "--set", "device=cuda"]) == 2
    assert "sees no CUDA device; use device=cpu" in capsys.readouterr().err
    assert not (tmp_path / "r").exists()


def test_configs_reproduce_dry_run_and_report_commands(tmp_path, capsys, monkeypatch):
    import mbrl_lib.hardware as hardware

    monkeypatch.setattr(hardware, "native_bf16_matmul", lambda device="cpu": False)  # an AVX2-only CPU
    assert mbrl(["configs"]) == 0
    names = capsys.readouterr().out.split()
    assert "halfcheetah_multi_iter" in names and "obstacles_1_iter" in names
    assert mbrl(["reproduce", "--results", str(tmp_path), "--only", "obstacles_1_iter", "--seeds", "1,2",
                 "--dry-run"]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == (f"[missing] mbrl run obstacles_1_iter --seed 1 --out {tmp_path}/obstacles_1_iter/seed1 "
                        "--no-progress")
    assert len(lines) == 6 and not any(tmp_path.iterdir())             # nothing was run
    # the bf16 twin would be refused on this CPU: skipped, in its place in the queue, with the reason
    assert lines[2].startswith("[skipped] obstacles_1_iter-planning_dtype-bfloat16 seed 1: ")
    assert "allow_slow_bfloat16=true" in lines[2] and lines[3].startswith("[skipped]")
    # the int8 twin runs on any CPU
    assert lines[4].startswith("[missing] mbrl run obstacles_1_iter --seed 1") and "planning_dtype=int8" in lines[4]
    assert mbrl(["reproduce", "--results", str(tmp_path), "--only", "obstacles_1_iter", "--seeds", "1",
                 "--dry-run", "--set", "allow_slow_bfloat16=true"]) == 0
    forced = capsys.readouterr().out.splitlines()
    assert forced[1].startswith("[missing] mbrl run obstacles_1_iter --seed 1") and "bfloat16" in forced[1]
    assert mbrl(["reproduce", "--only", "no_such_experiment", "--dry-run"]) == 2
    run_experiment(load_config("obstacles_1_iter", TINY_MPC[:-1] + ["num_iters=1"]),
                   tmp_path / "obstacles_1_iter" / "seed1")
    assert mbrl(["report", str(tmp_path), "--details"]) == 0
    text = capsys.readouterr().out
    assert "| obstacles_1_iter |" in text and "## Provenance" in text
    assert mbrl(["reproduce", "--results", str(tmp_path), "--only", "obstacles_1_iter", "--dry-run"]) == 0
    assert capsys.readouterr().out.startswith("[partial]") is False   # 1 of 1 iteration: done


def test_reproduce_exact_and_the_listing_says_what_is_left(tmp_path, capsys):
    # --only matches names containing it; --exact picks the one experiment of that name.
    assert mbrl(["reproduce", "--results", str(tmp_path), "--only", "halfcheetah_cem", "--dry-run"]) == 0
    assert len(capsys.readouterr().out.splitlines()) == 2                # CEM-4 and its CEM-2 variant
    assert mbrl(["reproduce", "--results", str(tmp_path), "--only", "halfcheetah_cem", "--exact", "--dry-run"]) == 0
    (line,) = capsys.readouterr().out.splitlines()
    assert "--out" in line and line.split("--out ")[1].startswith(f"{tmp_path}/halfcheetah_cem/seed1 ")
    assert mbrl(["reproduce", "--only", "halfcheetah_ce", "--exact", "--dry-run"]) == 2
    assert "names none of" in capsys.readouterr().err
    assert mbrl(["reproduce", "--exact", "--dry-run"]) == 2
    assert "--exact needs --only NAME" in capsys.readouterr().err

    # Folders as the runner leaves them (only what the listing reads): seed 1 finished in
    # 2 h, seed 2 stopped by a budget after 2 of the config's iterations, 600 s the last.
    cfg = load_config("obstacles_multi_iter").to_dict()
    n = int(cfg["num_iters"])
    info = {"segments": [{"cpu": "Test CPU", "torch_threads": 1}], "task_revision": 2}
    header = "iteration,eval_return,iter_seconds,wall_seconds\n"
    for seed, rows in ((1, n), (2, 2)):
        run = tmp_path / "obstacles_multi_iter" / f"seed{seed}"
        run.mkdir(parents=True)
        (run / "config.yaml").write_text(yaml.safe_dump(cfg))
        # seed 2 ran on a machine whose flags were recorded: the listing names them
        seg = {**info["segments"][0], **({"cpu_features": ["avx2", "avx512f"]} if seed == 2 else {})}
        # seed 1 was continued on another machine: its total time names both
        segs = [seg, {"cpu": "Other CPU", "torch_threads": 2}] if seed == 1 else [seg]
        (run / "run_info.json").write_text(json.dumps({**info, "segments": segs}))
        (run / "metrics.csv").write_text(header + "".join(f"{i},-30,600,{7200 * (i + 1) / n}\n" for i in range(rows)))
    assert mbrl(["reproduce", "--results", str(tmp_path), "--only", "obstacles_multi_iter", "--seeds", "1,2,3",
                 "--dry-run"]) == 0
    done, partial, missing = capsys.readouterr().out.splitlines()
    assert done.startswith("[done   ]") and "#" not in done
    assert partial.startswith("[partial]") and partial.endswith(
        f"# {n - 2} of {n} iterations left: about {(n - 2) * 600 / 3600:.1f} h at the pace of its last "
        "(Test CPU [avx2 avx512f], 1 thread)")
    assert missing.startswith("[missing]") and missing.endswith("# seed1 took 2.0 h (Test CPU, 1 thread; then Other CPU, 2 threads)")
    # with 6 minutes of budget, seed 3 is not started: iteration 0 took the other seeds 10 minutes
    assert mbrl(["reproduce", "--results", str(tmp_path), "--only", "obstacles_multi_iter", "--seeds", "3",
                 "--hours", "0.1"]) == 0
    err = capsys.readouterr().err
    assert "not starting obstacles_multi_iter seed 3: its iteration 0 took 10.0 min" in err
    assert "obstacles_multi_iter seed 3: missing" in err and not (tmp_path / "obstacles_multi_iter" / "seed3").exists()
    # seed 2 stopped inside iteration 2, after its collection (400 of its 600 s)
    seed2 = tmp_path / "obstacles_multi_iter" / "seed2"
    (seed2 / "checkpoints" / "000002-collected").mkdir(parents=True)
    (seed2 / "metrics.csv").write_text("iteration,eval_return,iter_seconds,wall_seconds,collect_seconds\n"
                                       + "".join(f"{i},-30,600,{600 * (i + 1)},400\n" for i in range(2)))
    assert mbrl(["reproduce", "--results", str(tmp_path), "--only", "obstacles_multi_iter", "--seeds", "2",
                 "--dry-run"]) == 0
    (partial,) = capsys.readouterr().out.splitlines()
    assert partial.endswith(f"# {n - 2} of {n} iterations left (iteration 2's data is collected): about "
                            f"{((n - 2) * 600 - 400) / 3600:.1f} h at the pace of its last (Test CPU [avx2 avx512f], 1 thread)")
    # a finished run on an older definition of its task says how to remake it
    info["task_revision"] = 1
    (tmp_path / "obstacles_multi_iter" / "seed1" / "run_info.json").write_text(json.dumps(info))
    assert mbrl(["reproduce", "--results", str(tmp_path), "--only", "obstacles_multi_iter", "--dry-run"]) == 0
    (old,) = capsys.readouterr().out.splitlines()
    assert old.startswith("[done   ]") and f"git rm -r {tmp_path}/obstacles_multi_iter/seed1" in old
