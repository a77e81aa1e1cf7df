"""The transitions' file layout: each state once, bit for bit, and the old layout still read."""

from __future__ import annotations

import numpy as np
import pytest
import torch

import mbrl_lib  # noqa: F401 -- registers the tasks
from mbrl_lib.data import (
    FIELDS,
    ModelReplayBuffer,
    RandomPolicy,
    ReplayBuffer,
    collect_episodes,
    make_vector_env,
    storage,
)


def bits(a: np.ndarray) -> bytes:
    return np.ascontiguousarray(a).tobytes()


def assert_same_bits(a: dict, b: dict) -> None:
    for f in FIELDS:
        assert a[f].dtype == b[f].dtype and a[f].shape == b[f].shape, f
        assert bits(a[f]) == bits(b[f]), f


@pytest.fixture(scope="module")
def collected() -> ReplayBuffer:
    """Real transitions of 3 hopper environments stepped together and stored as they come, one
    row per environment and step (interleaved), with episode ends (a hopper under random
    actions falls within tens of steps: terminated) and cuts (truncated at 30 steps)."""
    env = make_vector_env("Hopper-v5", 3, max_episode_steps=30)
    policy = RandomPolicy(env.single_action_space, seed=0)
    obs_dim, act_dim = env.single_observation_space.shape[0], env.single_action_space.shape[0]
    buf = ReplayBuffer(obs_dim, act_dim, 2500)         # fewer than the rows added: the ring wraps
    try:
        obs, _ = env.reset(seed=0)
        for _ in range(1000):
            act = policy(obs)
            nxt, rew, term, trunc, info = env.step(act)
            done = term | trunc
            final = nxt.copy()
            if done.any():        # SAME_STEP autoreset: the episode's last state is in final_obs
                final[done] = np.stack([info["final_obs"][i] for i in np.flatnonzero(done)])
            buf.add_batch(obs, act, rew, final, term)
            obs = nxt
    finally:
        env.close()
    return buf


def test_the_layout_gives_the_buffer_back_bit_for_bit(collected, tmp_path):
    rows = collected.all()
    assert rows["terminated"].any()                                   # episode ends are in it
    assert (~rows["terminated"] & (storage.find_next_rows(rows["obs"], rows["next_obs"]) < 0)).sum() > 10  # cuts
    link = storage.find_next_rows(rows["obs"], rows["next_obs"])
    offsets = set((link[link >= 0] - np.flatnonzero(link >= 0)).tolist())
    assert offsets == {3} and (link < 0).any()   # a state 3 rows on (3 environments), or kept itself
    collected.save(tmp_path / "b.npz")
    back = ReplayBuffer.load(tmp_path / "b.npz")
    assert (back.obs_dim, back.act_dim, back.capacity, len(back)) == (
        collected.obs_dim, collected.act_dim, collected.capacity, len(collected))
    assert_same_bits(back.all(), rows)
    # what sampling draws from the reloaded buffer is what the original gives
    for f in FIELDS:
        assert bits(back.sample(64, np.random.default_rng(1))[f]) == bits(collected.sample(64, np.random.default_rng(1))[f])


def test_odd_values_and_repeated_states_round_trip():
    rng = np.random.default_rng(0)
    obs = rng.normal(size=(50, 4)).astype(np.float32)
    obs[3] = [np.nan, -0.0, np.inf, 0.0]
    obs[10] = obs[20] = obs[30]                                       # the same state three times
    nxt = np.roll(obs, -1, axis=0).copy()
    nxt[7] = [0.0, np.nan, -np.inf, -0.0]                             # a state that no row holds
    rows = {"obs": obs, "act": rng.normal(size=(50, 2)).astype(np.float32),
            "rew": rng.normal(size=50).astype(np.float32), "next_obs": nxt,
            "terminated": rng.random(50) < 0.1}
    import tempfile
    from pathlib import Path

    path = Path(tempfile.mkdtemp()) / "odd.npz"
    storage.write(path, rows, meta=np.array([4, 2, 50]))
    back, meta = storage.read(path)
    assert_same_bits(back, rows)
    assert meta.tolist() == [4, 2, 50]
    empty = {f: v[:0] for f, v in rows.items()}
    storage.write(path, empty, meta=np.array([4, 2, 50]))
    assert_same_bits(storage.read(path)[0], empty)


def test_a_buffer_written_in_the_old_layout_still_loads(collected, tmp_path):
    # the layout ReplayBuffer.save wrote before mbrl_lib.data.storage (the committed checkpoints)
    old = tmp_path / "old.npz"
    np.savez_compressed(old, meta=np.array([collected.obs_dim, collected.act_dim, collected.capacity]),
                        **collected.all())
    back = ReplayBuffer.load(old)
    assert_same_bits(back.all(), collected.all())
    collected.save(tmp_path / "new.npz")
    assert_same_bits(ReplayBuffer.load(tmp_path / "new.npz").all(), back.all())


def test_a_checkpoint_buffer_costs_one_copy_of_its_transitions(tmp_path):
    """At most 1.1x one float32 copy of (obs + act + rew + flags) per transition, on 10,000 real
    half-cheetah transitions from 2 interleaved environments."""
    env = make_vector_env("mbrl_lib/HalfCheetah-v0", 2, max_episode_steps=500)
    try:
        res = collect_episodes(env, RandomPolicy(env.single_action_space, seed=0), num_steps=10_000, seed=0)
    finally:
        env.close()
    obs_dim, act_dim = env.single_observation_space.shape[0], env.single_action_space.shape[0]
    buf = ReplayBuffer(obs_dim, act_dim, 20_000)
    buf.add_trajectory(res.transitions)
    assert len(buf) >= 10_000
    buf.save(tmp_path / "b.npz")
    per_transition = (tmp_path / "b.npz").stat().st_size / len(buf)
    one_copy = (obs_dim + act_dim + 1 + 1) * 4
    assert per_transition <= 1.1 * one_copy, (per_transition, one_copy)
    # the plain layout stored every state twice
    np.savez_compressed(tmp_path / "old.npz", meta=np.array([obs_dim, act_dim, 20_000]), **buf.all())
    assert (tmp_path / "old.npz").stat().st_size / len(buf) > 1.5 * per_transition
    assert_same_bits(ReplayBuffer.load(tmp_path / "b.npz").all(), buf.all())


def test_model_rollouts_are_stored_once_per_state(tmp_path):
    """k-step model rollouts: the next states of step t are the states of step t + 1, a whole
    batch of rows later."""
    gen = torch.Generator().manual_seed(0)
    n, k, obs_dim, act_dim = 200, 5, 6, 2
    buf = ModelReplayBuffer(obs_dim, act_dim, 10_000)
    state = torch.randn(n, obs_dim, generator=gen)
    for _ in range(k):
        act = torch.randn(n, act_dim, generator=gen)
        nxt = state + 0.1 * torch.randn(n, obs_dim, generator=gen)
        buf.add({"obs": state, "act": act, "rew": torch.randn(n, generator=gen), "next_obs": nxt,
                 "terminated": torch.zeros(n, dtype=torch.bool)})
        state = nxt
    buf.save(tmp_path / "m.npz")
    again = ModelReplayBuffer(obs_dim, act_dim, 10_000)
    again.load_from(tmp_path / "m.npz")
    for f in FIELDS:
        assert torch.equal(again.all()[f], buf.all()[f]), f
    rows = {f: v.numpy() for f, v in buf.all().items()}
    link = storage.find_next_rows(rows["obs"], rows["next_obs"])
    assert (link[: n * (k - 1)] == np.arange(n, n * k)).all() and (link[n * (k - 1):] < 0).all()
    with pytest.raises(ValueError, match="this buffer holds"):
        ModelReplayBuffer(obs_dim + 1, act_dim, 10).load_from(tmp_path / "m.npz")


def test_a_newer_format_is_refused_with_a_clear_message(tmp_path):
    path = tmp_path / "future.npz"
    np.savez(path, format=np.array([99]), meta=np.array([1, 1, 1]))
    with pytest.raises(ValueError, match="format 99; this mbrl_lib reads formats 1 and 2"):
        storage.read(path)

