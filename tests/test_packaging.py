"""``pip install .`` alone (no requirements.txt) gives a working ``mbrl`` command.

Slow (a fresh virtual environment, torch included, from pip's cache or the package index):
marked ``slow``; ``make test`` runs it, ``pytest -m 'not slow'`` skips it. ``--no-compile``:
byte-compiling the 5 GB of torch and its CUDA libraries took a fifth of the test's time, and the
command's first run compiles what it imports anyway.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.slow
def test_pip_install_dot_in_a_clean_venv_runs_a_tiny_experiment(tmp_path):
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(with_pip=True, clear=True).create(env_dir)
    python = env_dir / "bin" / "python"
    # a copy of what the package is built from, so that the build writes nothing into the checkout
    src = tmp_path / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md"):
        shutil.copy(ROOT / name, src / name)
    shutil.copytree(ROOT / "mbrl_lib", src / "mbrl_lib", ignore=shutil.ignore_patterns("__pycache__"))
    install = subprocess.run([str(python), "-m", "pip", "install", "--quiet", "--no-compile", str(src)],
                             capture_output=True, text=True, timeout=1500)
    assert install.returncode == 0, install.stderr[-3000:]
    out = tmp_path / "run"
    tiny = ["initial_batch_size=200", "num_agent_train_steps_per_iter=5", "hidden_size=16",
            "mpc_num_action_sequences=16", "mpc_horizon=3", "num_eval_trajectories=2", "ep_len=20",
            "num_envs=2", "num_threads=1", "train_batch_size=32"]
    run = subprocess.run([str(env_dir / "bin" / "mbrl"), "run", "obstacles_1_iter", "--out", str(out),
                          "--no-progress", "--set", *tiny],
                         capture_output=True, text=True, timeout=600, cwd=tmp_path,
                         env={k: v for k, v in os.environ.items() if k != "PYTHONPATH"})
    assert run.returncode == 0, run.stderr[-3000:]
    assert "final iteration 0" in run.stdout
    for name in ("metrics.csv", "config.yaml", "run_info.json", "plots/eval_return.png"):
        assert (out / name).exists(), name
    assert list((out / "tb").glob("events.out.tfevents*"))   # tensorboard came with the install
