"""One typed batch and one buffer interface for real and model data, SAC and MBPO."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mbrl_lib.agents import SACAgent, SACConfig, mixed_batch
from mbrl_lib.data import FIELDS, Batch, ModelReplayBuffer, ReplayBuffer

OBS, ACT = 3, 2


def _rows(n: int, seed: int = 0) -> Batch:
    rng = np.random.default_rng(seed)
    return Batch(rng.normal(size=(n, OBS)).astype(np.float32), rng.uniform(-1, 1, (n, ACT)).astype(np.float32),
                 rng.normal(size=n).astype(np.float32), rng.normal(size=(n, OBS)).astype(np.float32),
                 rng.random(n) < 0.1)


@pytest.mark.parametrize("make", [lambda: ReplayBuffer(OBS, ACT, 50), lambda: ModelReplayBuffer(OBS, ACT, 50)])
def test_both_buffers_take_and_give_batches_through_one_interface(make):
    buf = make()
    rows = _rows(60)
    buf.add(rows)                                 # more than the capacity: the newest 50 stay
    assert len(buf) == 50 and buf.capacity == 50
    kept = buf.all()
    assert isinstance(kept, Batch) and kept.size == 50
    assert np.allclose(np.asarray(kept.obs), rows.obs[-50:]) and np.array_equal(np.asarray(kept.terminated),
                                                                                 rows.terminated[-50:])
    drawn = buf.sample(7, np.random.default_rng(1))
    assert isinstance(drawn, Batch) and drawn.size == 7 and set(drawn) == set(FIELDS)
    again = make()
    again.add(dict(kept))                         # a plain mapping works as well
    assert np.array_equal(np.asarray(again.all().rew), np.asarray(kept.rew))


def test_a_batch_names_what_is_missing_or_misshapen():
    with pytest.raises(ValueError, match=r"ReplayBuffer.add is missing \['terminated'\]"):
        ReplayBuffer(OBS, ACT, 5).add({k: v for k, v in _rows(2).items() if k != "terminated"})
    bad = Batch(*(_rows(4)[k] for k in FIELDS[:-1]), np.zeros(3, bool))
    with pytest.raises(ValueError, match=r"terminated must have shape \(4,\), got \(3,\)"):
        bad.check(OBS, ACT, "a test batch")


def test_sac_and_the_mixed_batch_speak_batches():
    real, model = ReplayBuffer(OBS, ACT, 100), ModelReplayBuffer(OBS, ACT, 100)
    real.add(_rows(40, 1))
    model.add(_rows(40, 2).to_torch("cpu"))
    batch = mixed_batch(real, model, 16, 0.25, np.random.default_rng(0), torch.Generator().manual_seed(0))
    assert isinstance(batch, Batch) and batch.size == 16 and batch.obs.dtype == torch.float32
    assert batch.terminated.dtype == torch.bool
    agent = SACAgent(OBS, ACT, [-1.0] * ACT, [1.0] * ACT, SACConfig(hidden_sizes=(8,), batch_size=16), seed=0)
    assert set(agent.update(batch)) >= {"critic_loss", "actor_loss"}
    with pytest.raises(ValueError, match="SACAgent: batch is missing"):
        agent.update({"obs": batch.obs})
