"""Replay buffer and episode collection."""

import gymnasium as gym
import numpy as np
import pytest

from mbrl_lib.data import FIELDS, RandomPolicy, ReplayBuffer, collect_episodes, make_vector_env


def _batch(n, obs_dim=3, act_dim=2, start=0):
    obs = np.arange(start, start + n, dtype=np.float32)[:, None].repeat(obs_dim, 1)
    return obs, np.ones((n, act_dim)), np.arange(start, start + n), obs + 1, np.zeros(n, bool)


def test_buffer_fifo_wraps_and_keeps_newest():
    buf = ReplayBuffer(3, 2, capacity=5)
    buf.add_batch(*_batch(3))
    buf.add_batch(*_batch(4, start=3))
    assert len(buf) == 5
    np.testing.assert_array_equal(buf.all()["rew"], [2, 3, 4, 5, 6])  # oldest first
    buf.add_batch(*_batch(12, start=100))  # more than capacity at once
    np.testing.assert_array_equal(buf.all()["rew"], np.arange(107, 112))


def test_buffer_sample_only_stored_rows():
    buf = ReplayBuffer(3, 2, capacity=100)
    buf.add_batch(*_batch(7))
    sample = buf.sample(1000, np.random.default_rng(0))
    assert set(np.unique(sample["rew"])) <= set(range(7))
    assert sample["obs"].shape == (1000, 3) and sample["terminated"].dtype == bool
    np.testing.assert_allclose(sample["next_obs"], sample["obs"] + 1)  # rows stay aligned


def test_buffer_save_load_roundtrip(tmp_path):
    buf = ReplayBuffer(3, 2, capacity=4)
    buf.add_batch(*_batch(6))
    buf.save(tmp_path / "b.npz")
    back = ReplayBuffer.load(tmp_path / "b.npz")
    assert len(back) == 4 and back.capacity == 4
    for f in FIELDS:
        np.testing.assert_array_equal(back.all()[f], buf.all()[f])


def test_buffer_bad_input_names_the_field():
    buf = ReplayBuffer(3, 2, capacity=4)
    obs, act, rew, nxt, term = _batch(2)
    with pytest.raises(ValueError, match="act must have shape"):
        buf.add_batch(obs, act[:, :1], rew, nxt, term)
    with pytest.raises(ValueError, match=r"obs must have shape \(N, 3\)"):
        buf.add_batch(obs[:, :2], act, rew, nxt, term)
    with pytest.raises(ValueError, match="empty"):
        ReplayBuffer(3, 2, 4).sample(1, np.random.default_rng(0))
    with pytest.raises(ValueError, match="capacity"):
        ReplayBuffer(3, 2, 0)


def test_collect_whole_episodes_by_steps():
    env = make_vector_env("Pendulum-v1", num_envs=3)
    result = collect_episodes(env, RandomPolicy(env.single_action_space, seed=0), num_steps=500, seed=0)
    # Pendulum episodes are 200 steps: 3 episodes cover 500 steps, none is cut
    assert list(result.episode_lengths) == [200, 200, 200]
    assert result.transitions["obs"].shape == (600, 3)
    np.testing.assert_allclose(result.episode_returns, [t["rew"].sum() for t in result.trajectories])
    # consecutive steps chain: next_obs[t] == obs[t+1] inside an episode
    traj = result.trajectories[0]
    np.testing.assert_allclose(traj["next_obs"][:-1], traj["obs"][1:])


def test_collect_starts_no_surplus_episode_when_envs_finish_together():
    # 4 envs with fixed 200-step episodes all finish at step 200 and again at 400: a budget of
    # 1000 steps needs one more episode after the first four, not four more.
    env = make_vector_env("Pendulum-v1", num_envs=4)
    result = collect_episodes(env, RandomPolicy(env.single_action_space, seed=0), num_steps=1000, seed=0)
    assert list(result.episode_lengths) == [200] * 5
    assert result.transitions["obs"].shape == (1000, 3)


def test_collect_by_episodes_and_reset_calls():
    class CountingPolicy(RandomPolicy):
        resets = 0

        def reset(self, mask):
            self.resets += int(np.sum(mask))

    env = make_vector_env("Pendulum-v1", num_envs=2)
    pi = CountingPolicy(env.single_action_space, seed=1)
    result = collect_episodes(env, pi, num_episodes=3, seed=1)
    assert len(result.episode_returns) == 3
    assert pi.resets >= 2 + 2  # the first reset of both envs, then each finished episode


def test_collect_is_reproducible():
    env = make_vector_env("Pendulum-v1", num_envs=2)
    a = collect_episodes(env, RandomPolicy(env.single_action_space, seed=3), num_episodes=2, seed=5)
    b = collect_episodes(env, RandomPolicy(env.single_action_space, seed=3), num_episodes=2, seed=5)
    np.testing.assert_array_equal(a.transitions["obs"], b.transitions["obs"])


def test_collect_rejects_bad_budget():
    env = make_vector_env("Pendulum-v1", num_envs=1)
    pi = RandomPolicy(env.single_action_space, seed=0)
    with pytest.raises(ValueError, match="exactly one"):
        collect_episodes(env, pi)
    with pytest.raises(ValueError, match="SAME_STEP"):
        collect_episodes(gym.make_vec("Pendulum-v1", 1, vectorization_mode="sync"), pi, num_steps=5)
