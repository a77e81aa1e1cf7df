"""The first assignment's cheetah (HalfCheetah2017-v0), its planner cost, and its settings."""

from __future__ import annotations

import gymnasium as gym
import numpy as np
import pytest
import torch

import mbrl_lib  # noqa: F401 -- registers the tasks
from mbrl_lib.campaign.summaries import run_returns
from mbrl_lib.envs import get_task
from mbrl_lib.envs.half_cheetah_2017 import DT, LEG_LIMITS
from mbrl_lib.experiments import load_config, run_experiment
from mbrl_lib.experiments.run_folder import read_metrics
from mbrl_lib.models import DynamicsModel

ENV = "mbrl_lib/HalfCheetah2017-v0"


def test_observation_layout_and_episode():
    env = gym.make(ENV)
    assert gym.spec(ENV).max_episode_steps == 1000 and env.unwrapped.frame_skip == 1
    assert env.unwrapped.dt == pytest.approx(0.01) == DT
    obs, _ = env.reset(seed=0)
    assert obs.shape == (20,) and env.observation_space.shape == (20,)
    u = env.unwrapped
    for _ in range(5):
        obs, _, terminated, truncated, _ = env.step(env.action_space.sample())
        np.testing.assert_array_equal(obs[:8], u.data.qpos[1:])
        np.testing.assert_array_equal(obs[8:17], u.data.qvel)
        np.testing.assert_array_equal(obs[17:20], u.data.xpos[u.model.body("torso").id])
        assert obs[17] == pytest.approx(u.data.qpos[0], abs=1e-12)     # the frame origin's x is qpos[0]
        assert not terminated and not truncated
    steps, done = 0, False
    env.reset(seed=1)
    while not done:
        _, _, terminated, truncated, _ = env.step(np.zeros(6))
        steps, done = steps + 1, terminated or truncated
    assert steps == 1000 and not terminated


def test_reset_noise_is_the_starter_codes():
    env = gym.make(ENV).unwrapped
    qpos, qvel = [], []
    for seed in range(300):
        env.reset(seed=seed)
        qpos.append(env.data.qpos - env.init_qpos)
        qvel.append(env.data.qvel - env.init_qvel)
    qpos, qvel = np.array(qpos), np.array(qvel)
    assert np.abs(qpos).max() <= 0.1 and np.abs(qpos).max() > 0.095        # U(-0.1, 0.1)
    assert qpos.std() == pytest.approx(0.2 / np.sqrt(12), rel=0.1)
    assert qvel.std() == pytest.approx(0.1, rel=0.1) and np.abs(qvel).max() > 0.25   # 0.1 N(0, 1)


def test_batched_reward_equals_env_step_on_1000_random_steps():
    env = gym.make(ENV)
    task = get_task(ENV)
    assert task.reward_is_exact and task.episode_length == 1000 and (task.obs_dim, task.act_dim) == (20, 6)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    states, acts, nexts, rewards = [], [], [], []
    for _ in range(1000):
        act = rng.uniform(-1, 1, 6)
        nxt, rew, *_ = env.step(act)
        states.append(obs), acts.append(act), nexts.append(nxt), rewards.append(rew)
        obs = nxt
    batched = task.reward(torch.tensor(np.array(states)), torch.tensor(np.array(acts)), torch.tensor(np.array(nexts)))
    np.testing.assert_allclose(batched.numpy(), np.array(rewards), rtol=1e-9, atol=1e-9)


def per_state_cost(s: np.ndarray, s_next: np.ndarray) -> float:
    """The assignment's cost function, one state at a time, as its text gives it."""
    cost = 0.0
    cost += 10.0 if s[5] >= 0.2 else 0.0
    cost += 10.0 if s[6] >= 0.0 else 0.0
    cost += 10.0 if s[7] >= 0.0 else 0.0
    cost -= (s_next[17] - s[17]) / 0.01
    return cost


def test_batched_planning_cost_equals_the_per_state_formula():
    task = get_task(ENV)
    assert LEG_LIMITS == ((5, 0.2), (6, 0.0), (7, 0.0))
    rng = np.random.default_rng(1)
    s = rng.normal(0, 0.3, size=(500, 20))
    s[:50, 5], s[50:100, 6], s[100:150, 7] = 0.2, 0.0, 0.0           # on the thresholds: counted
    s_next = s + rng.normal(0, 0.01, size=s.shape)
    a = rng.uniform(-1, 1, size=(500, 6))
    batched = task.plan_reward(torch.tensor(s), torch.tensor(a), torch.tensor(s_next)).numpy()
    expected = -np.array([per_state_cost(x, y) for x, y in zip(s, s_next, strict=True)])
    np.testing.assert_allclose(batched, expected, rtol=1e-12, atol=1e-9)
    # no control term, and the reward the runs report is another function
    assert not np.allclose(task.reward(torch.tensor(s), torch.tensor(a), torch.tensor(s_next)).numpy(), batched)
    # leading batch shapes broadcast, as every task function's
    assert task.plan_reward(torch.tensor(s[:6]).reshape(2, 3, 20), torch.tensor(a[:6]).reshape(2, 3, 6),
                            torch.tensor(s_next[:6]).reshape(2, 3, 20)).shape == (2, 3)
    other = get_task("mbrl_lib/HalfCheetah-v0")            # a task without an objective of its own
    assert other.planning_reward is None and other.plan_reward is other.reward


def test_planners_score_with_the_planning_cost():
    from mbrl_lib.planning import imagine_returns

    class Identity(torch.nn.Module):
        """A 'model' that moves the torso forward by 0.01 m per unit of the first action."""
        ensemble_size, obs_dim, act_dim = 1, 20, 6

        def predict_members(self, state, act, sample=False, generator=None):
            nxt = state.clone()
            nxt[..., 17] = nxt[..., 17] + 0.01 * act[..., 0]
            return nxt

    task = get_task(ENV)
    start = torch.zeros(1, 20, dtype=torch.float64)
    start[0, 5] = 0.5                                   # front thigh up: +10 per step in the cost
    seqs = torch.zeros(1, 2, 3, 6, dtype=torch.float64)     # 1 episode, 2 candidates of 3 steps
    seqs[0, 1, :, 0] = 1.0
    returns = imagine_returns(Identity(), task, start, seqs)
    # minus the cost summed over 3 steps: 3 x (-10 - 10 [fshin >= 0] - 10 [ffoot >= 0]) + forward motion
    np.testing.assert_allclose(returns.flatten().numpy(), [-90.0, -90.0 + 3.0], atol=1e-9)


def test_epochs_use_every_row_once_per_pass():
    model = DynamicsModel(3, 1, ensemble_size=2, hidden_sizes=(8,))
    rng = np.random.default_rng(0)
    data = {"obs": rng.normal(size=(1000, 3)).astype(np.float32), "act": rng.normal(size=(1000, 1)).astype(np.float32)}
    data["next_obs"] = data["obs"] + 0.1
    model.update_normalizer(data["obs"], data["act"], data["next_obs"])
    seen = []
    real = torch.Tensor.index_select

    def spy(self, dim, index):
        seen.append(index.clone())
        return real(self, dim, index)

    torch.Tensor.index_select = spy
    try:
        result = model.train_steps(data, num_steps=0, epochs=2, batch_size=300, generator=0)
    finally:
        torch.Tensor.index_select = real
    assert result.num_steps == 2 * 4                    # ceil(1000 / 300) batches per pass
    blocks = [i.view(2, -1) for i in seen[::2]]         # x and y are selected with one index each
    assert [b.shape[1] for b in blocks] == [300, 300, 300, 100] * 2
    for p in range(2):
        rows = torch.cat(blocks[4 * p: 4 * p + 4], dim=1)
        for member in range(2):
            assert sorted(rows[member].tolist()) == list(range(1000))   # each row exactly once


def test_the_configs_are_the_assignments():
    cfg = load_config("halfcheetah_2017_onpolicy")
    assert cfg.env_id == ENV and cfg.num_iters == 16 and cfg.ep_len is None
    assert (cfg.initial_batch_size, cfg.batch_size, cfg.num_envs, cfg.num_eval_trajectories) == (10000, 10000, 10, 0)
    assert (cfg.ensemble_size, cfg.num_layers, cfg.hidden_size, cfg.activation) == (1, 2, 500, "relu")
    assert (cfg.learning_rate, cfg.train_batch_size, cfg.model_train_epochs) == (1e-3, 512, 60)
    assert (cfg.mpc_strategy, cfg.mpc_num_action_sequences, cfg.mpc_horizon) == ("random", 1000, 15)
    first = load_config("halfcheetah_2017_random")
    assert first.num_iters == 2 and {k: v for k, v in first.to_dict().items() if k not in ("name", "num_iters")} == {
        k: v for k, v in cfg.to_dict().items() if k not in ("name", "num_iters")}


def test_a_tiny_run_logs_the_on_policy_paths(tmp_path):
    overrides = ["num_iters=3", "initial_batch_size=200", "batch_size=200", "num_envs=4", "ep_len=50",
                 "hidden_size=16", "model_train_epochs=2", "mpc_num_action_sequences=16", "mpc_horizon=3",
                 "progress=false", "num_threads=1"]
    cfg = load_config("halfcheetah_2017_onpolicy", overrides)
    run_experiment(cfg, tmp_path / "run")
    rows = read_metrics(tmp_path / "run" / "metrics.csv")
    for r in rows:
        assert r["train_episodes"] == 4 and np.isnan(r["eval_return"])
        assert r["train_return_min"] <= r["train_return"] <= r["train_return_max"] and r["train_return_std"] >= 0
    assert run_returns(rows, cfg.to_dict()) == [r["train_return"] for r in rows]
    losses = read_metrics(tmp_path / "run" / "model_loss.csv")
    # 2 epochs over 200, 400 and 600 rows in batches of 512: 1 + 1, 1 + 1 and 2 + 2 steps
    assert [sum(1 for x in losses if x["iteration"] == it) for it in range(3)] == [2, 2, 4]
