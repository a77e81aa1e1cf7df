"""MBPO as its paper runs it (``algorithm: mbpo_paper``), at tiny scale: the order of its
operations within an epoch, the real share of its SAC batches, the model buffer's retention, the
rollout-length schedule, and a resume that gives the uninterrupted run."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import mbrl_lib.algorithms.mbpo_paper as paper
from mbrl_lib.configs import ConfigError
from mbrl_lib.data import ModelReplayBuffer
from mbrl_lib.experiments import load_config, run_experiment
from mbrl_lib.experiments.fingerprint import TINY_MBPO_PAPER
from mbrl_lib.experiments.run_folder import read_metrics


def tiny(extra=()):
    return load_config("halfcheetah_v5_mbpo_paper", overrides=[*TINY_MBPO_PAPER, "progress=false", "num_threads=1", *extra])


def test_the_shipped_config_is_the_papers_halfcheetah_setting():
    cfg = load_config("halfcheetah_v5_mbpo_paper")
    assert (cfg.env_id, cfg.initial_batch_size + cfg.batch_size * (cfg.num_iters - 1)) == ("HalfCheetah-v5", 100_000)
    assert (cfg.ensemble_size, cfg.model_num_elites, cfg.num_layers, cfg.hidden_size, cfg.activation) == (7, 5, 4, 200, "silu")
    assert (cfg.model_head, cfg.model_train_every, cfg.model_holdout_fraction, cfg.model_holdout_max) == ("gaussian", 250, 0.2, 5000)
    assert (cfg.mbpo_rollouts_per_train, cfg.mbpo_rollout_length, cfg.mbpo_model_retain_epochs) == (100_000, 1, 1)
    assert (cfg.sac_updates_per_step, cfg.sac_batch_size, cfg.mbpo_real_ratio) == (40, 256, 0.05)
    assert (cfg.sac_learn_temperature, cfg.sac_target_entropy, cfg.sac_num_layers, cfg.sac_hidden_size) == (True, -3.0, 2, 256)
    assert (cfg.sac_learning_rate, cfg.sac_discount, cfg.sac_tau) == (3e-4, 0.99, 5e-3)
    sac = load_config("halfcheetah_v5_sac")
    assert (sac.mbpo_rollout_length, sac.sac_updates_per_step, sac.num_iters) == (0, 1, cfg.num_iters)


def test_an_epoch_trains_branches_steps_and_updates_in_the_papers_order(tmp_path, monkeypatch):
    events: list[tuple] = []
    real_train, real_branch = paper.MBPOPaper.train_model, paper.MBPOPaper.branch
    real_mix = paper.mixed_batch

    def train(self, it, t):
        events.append(("train", it, t, len(self.real)))
        return real_train(self, it, t)

    def branch(self, it, t, gen):
        before = len(self.imagined)
        real_branch(self, it, t, gen)
        events.append(("branch", it, t, len(self.imagined) - before))

    def mix(real, imagined, batch_size, ratio, *args, **kwargs):
        events.append(("update", len(real), ratio, batch_size))
        return real_mix(real, imagined, batch_size, ratio, *args, **kwargs)

    monkeypatch.setattr(paper.MBPOPaper, "train_model", train)
    monkeypatch.setattr(paper.MBPOPaper, "branch", branch)
    monkeypatch.setattr(paper, "mixed_batch", mix)
    cfg = tiny()
    rows = run_experiment(cfg, tmp_path / "run", plots=False, log=False)
    # epoch 0: the random data, then the first model, and no SAC update
    assert events[0] == ("train", 0, 0, cfg.initial_batch_size)
    epoch1 = events[1:]
    trains = [e for e in epoch1 if e[0] == "train"]
    # a training (then a batch of rollouts) every model_train_every real steps
    assert [e[2] for e in trains] == list(range(0, cfg.batch_size, cfg.model_train_every))
    assert [e[3] for e in trains] == [cfg.initial_batch_size + t for t in range(0, cfg.batch_size, cfg.model_train_every)]
    branches = [e for e in epoch1 if e[0] == "branch"]
    assert [e[3] for e in branches] == [cfg.mbpo_rollouts_per_train * cfg.mbpo_rollout_length] * len(trains)
    # sac_updates_per_step updates after each real step, each batch 5% real once model data exists
    updates = [e for e in epoch1 if e[0] == "update"]
    assert len(updates) == cfg.batch_size * cfg.sac_updates_per_step
    real_sizes = [e[1] for e in updates]
    assert real_sizes == sorted(real_sizes) and real_sizes[0] == cfg.initial_batch_size + 1
    assert {e[2] for e in updates} == {cfg.mbpo_real_ratio} and {e[3] for e in updates} == {cfg.sac_batch_size}
    assert rows[-1]["env_steps"] == cfg.initial_batch_size + cfg.batch_size
    # the model buffer holds one epoch of rollouts: two batches of 30 one-step branches
    assert rows[-1]["model_buffer_size"] == paper.model_buffer_capacity(cfg, 1) == 60
    assert rows[-1]["model_elites"] == cfg.model_num_elites


def test_a_mixed_batch_of_the_loop_is_five_percent_real():
    from mbrl_lib.agents import mixed_batch
    from mbrl_lib.data import ReplayBuffer

    real = ReplayBuffer(2, 1, 100)
    real.add({"obs": np.zeros((100, 2), np.float32), "act": np.zeros((100, 1), np.float32),
              "rew": np.ones(100, np.float32), "next_obs": np.zeros((100, 2), np.float32),
              "terminated": np.zeros(100, bool)})
    model = ModelReplayBuffer(2, 1, 1000)
    model.add({"obs": torch.zeros(1000, 2), "act": torch.zeros(1000, 1), "rew": torch.zeros(1000),
               "next_obs": torch.zeros(1000, 2), "terminated": torch.zeros(1000, dtype=torch.bool)})
    batch = mixed_batch(real, model, 256, 0.05, np.random.default_rng(0))
    assert int(batch["rew"].sum()) == round(0.05 * 256) == 13


def test_the_model_buffer_keeps_the_newest_when_it_is_resized():
    buf = ModelReplayBuffer(1, 1, 6)
    for start in (0, 4, 8):           # 12 transitions through a buffer of 6: 6..11 remain
        buf.add({"obs": torch.arange(start, start + 4.0)[:, None], "act": torch.zeros(4, 1), "rew": torch.zeros(4),
                 "next_obs": torch.zeros(4, 1), "terminated": torch.zeros(4, dtype=torch.bool)})
    buf.resize(4)
    assert buf.all()["obs"][:, 0].tolist() == [8.0, 9.0, 10.0, 11.0]
    buf.resize(10)
    assert buf.capacity == 10 and buf.all()["obs"][:, 0].tolist() == [8.0, 9.0, 10.0, 11.0]


def test_the_rollout_length_follows_the_schedule_and_sizes_the_buffer(tmp_path):
    cfg = tiny(["num_iters=3", "mbpo_rollout_length_max=3", "mbpo_rollout_ramp_start=1", "mbpo_rollout_ramp_end=2"])
    rows = run_experiment(cfg, tmp_path / "run", plots=False, log=False)
    assert [r["rollout_length"] for r in rows] == [1, 1, 3]
    # one epoch's rollouts at each epoch's length (no branch ends early at this tiny scale)
    assert [r["model_buffer_size"] for r in rows] == [0, 60, 180]


def test_bad_settings_stop_before_any_work():
    with pytest.raises(ConfigError, match="multiple of model_train_every"):
        tiny(["batch_size=50"])
    with pytest.raises(ConfigError, match="set mbpo_real_ratio"):
        tiny(["mbpo_real_ratio=null"])
    with pytest.raises(ConfigError, match="model_num_elites"):
        tiny(["model_num_elites=9"])


def test_an_interrupted_run_resumes_to_the_uninterrupted_one(tmp_path, monkeypatch):
    cfg = tiny(["num_iters=3"])
    full = run_experiment(cfg, tmp_path / "full", plots=False, log=False)
    real_evaluate = paper.evaluate

    def interrupt_in_epoch_2(cfg_, policy, iteration, progress):
        if iteration == 2:
            raise KeyboardInterrupt
        return real_evaluate(cfg_, policy, iteration, progress)

    monkeypatch.setattr(paper, "evaluate", interrupt_in_epoch_2)
    with pytest.raises(KeyboardInterrupt):
        run_experiment(cfg, tmp_path / "cut", plots=False, log=False)
    monkeypatch.setattr(paper, "evaluate", real_evaluate)
    resumed = run_experiment(cfg, tmp_path / "cut", resume=True, plots=False, log=False)
    for a, b in zip(full, resumed, strict=True):
        for key in ("env_steps", "eval_return", "dynamics_loss", "model_holdout_loss", "sac_q_mean", "model_buffer_size"):
            assert a[key] == pytest.approx(b[key], rel=1e-6, abs=1e-7, nan_ok=True), key
    assert read_metrics(tmp_path / "cut" / "model_loss.csv") == read_metrics(tmp_path / "full" / "model_loss.csv")
