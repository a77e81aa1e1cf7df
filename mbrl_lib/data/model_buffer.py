"""The replay buffer of model transitions: torch tensors on the model's device."""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import torch

from mbrl_lib.data import storage
from mbrl_lib.data.batch import FIELDS, Batch


class ModelReplayBuffer:
    """A FIFO of model-generated transitions kept as torch tensors on ``device``.

    The interface of every buffer (:class:`~mbrl_lib.data.batch.TransitionBuffer`) and the same
    fields as :class:`~mbrl_lib.data.ReplayBuffer` (obs (N, obs_dim), act (N, act_dim), rew (N,),
    next_obs (N, obs_dim), terminated (N,) bool), but adding and sampling never leave torch, so
    imagined data does not round-trip through numpy (or off the GPU). MBPO's paper sizes it to
    hold only the rollouts of the last few model-training epochs (old model data was made by an
    older model and policy); the second assignment keeps every transition in one large buffer,
    and ``mbpo_model_buffer_size`` chooses between the two.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        capacity: int,
        device: str | torch.device = "cpu",
        dtype: torch.dtype = torch.float32,
    ) -> None:
        for name, value in (("obs_dim", obs_dim), ("act_dim", act_dim), ("capacity", capacity)):
            if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"ModelReplayBuffer: {name} must be a positive int, got {value!r}")
        self.obs_dim, self.act_dim, self.capacity = int(obs_dim), int(act_dim), int(capacity)
        self.device = torch.device(device)
        self.dtype = dtype
        kw: dict[str, Any] = {"device": self.device, "dtype": dtype}
        self.obs = torch.zeros(capacity, obs_dim, **kw)
        self.act = torch.zeros(capacity, act_dim, **kw)
        self.rew = torch.zeros(capacity, **kw)
        self.next_obs = torch.zeros(capacity, obs_dim, **kw)
        self.terminated = torch.zeros(capacity, dtype=torch.bool, device=self.device)
        self._next = 0
        self._size = 0

    def __len__(self) -> int:
        return self._size

    def clear(self) -> None:
        """Forget all stored transitions."""
        self._next = 0
        self._size = 0

    def add(self, transitions: Mapping[str, Any]) -> None:
        """Append N transitions (a :class:`Batch` or a mapping with the five fields, e.g. from
        :func:`~mbrl_lib.agents.branch_rollouts`).

        Once full, the oldest transitions are overwritten; if N > capacity only the newest
        ``capacity`` are kept.
        """
        missing = [k for k in FIELDS if k not in transitions]
        if missing:
            raise ValueError(f"ModelReplayBuffer.add: missing fields {missing}; need {FIELDS}")
        data = {k: torch.as_tensor(transitions[k], device=self.device) for k in FIELDS}
        n = data["obs"].shape[0]
        expected = {
            "obs": (n, self.obs_dim),
            "act": (n, self.act_dim),
            "rew": (n,),
            "next_obs": (n, self.obs_dim),
            "terminated": (n,),
        }
        for k, shape in expected.items():
            if tuple(data[k].shape) != shape:
                raise ValueError(f"ModelReplayBuffer.add: {k} must have shape {shape}, got {tuple(data[k].shape)}")
        if n == 0:
            return
        if n > self.capacity:
            data = {k: v[-self.capacity :] for k, v in data.items()}
            n = self.capacity
        idx = (self._next + torch.arange(n, device=self.device)) % self.capacity
        for k in FIELDS:
            getattr(self, k)[idx] = data[k].to(getattr(self, k).dtype)
        self._next = (self._next + n) % self.capacity
        self._size = min(self._size + n, self.capacity)

    def resize(self, capacity: int) -> None:
        """Hold at most ``capacity`` transitions from now on, keeping the newest (MBPO reallocates
        its model pool so whenever the rollout length, and with it an epoch's rollouts, changes)."""
        if isinstance(capacity, bool) or not isinstance(capacity, (int, np.integer)) or capacity < 1:
            raise ValueError(f"ModelReplayBuffer.resize: capacity must be a positive int, got {capacity!r}")
        if int(capacity) == self.capacity:
            return
        kept = self.all()
        fresh = ModelReplayBuffer(self.obs_dim, self.act_dim, int(capacity), self.device, self.dtype)
        fresh.add(kept)
        self.__dict__.update(fresh.__dict__)

    def sample(
        self, batch_size: int, rng: np.random.Generator | torch.Generator | None = None
    ) -> Batch:
        """``batch_size`` transitions drawn uniformly with replacement (dict of tensors on ``device``).

        ``rng`` is a torch generator (on ``device``) or a numpy generator; None uses torch's global one.
        """
        if self._size == 0:
            raise ValueError("ModelReplayBuffer.sample: the buffer is empty; add transitions first")
        if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
            raise ValueError(f"ModelReplayBuffer.sample: batch_size must be an int >= 1, got {batch_size!r}")
        if isinstance(rng, np.random.Generator):
            idx = torch.as_tensor(rng.integers(0, self._size, size=batch_size), device=self.device)
        else:
            idx = torch.randint(0, self._size, (int(batch_size),), generator=rng, device=self.device)
        # order does not matter for uniform sampling, so the ring's start offset is irrelevant
        return Batch(*(getattr(self, k)[idx] for k in FIELDS))

    def all(self) -> Batch:
        """The stored transitions, oldest first (copies)."""
        if self._size < self.capacity:
            order = torch.arange(self._size, device=self.device)
        else:
            order = (self._next + torch.arange(self.capacity, device=self.device)) % self.capacity
        return Batch(*(getattr(self, k)[order] for k in FIELDS))

    def save(self, path: str | Path) -> None:
        """Write the stored transitions (oldest first) to ``path``, each state once
        (:mod:`mbrl_lib.data.storage`: a k-step rollout's next states are its later states)."""
        rows = {k: v.cpu().numpy() for k, v in self.all().items()}
        storage.write(path, rows, meta=np.array([self.obs_dim, self.act_dim, self.capacity]))

    def load_from(self, path: str | Path) -> None:
        """Append the transitions of a file written by :meth:`save` (oldest first)."""
        rows, meta = storage.read(path)
        if (int(meta[0]), int(meta[1])) != (self.obs_dim, self.act_dim):
            raise ValueError(f"{path}: transitions of ({int(meta[0])}, {int(meta[1])})-dimensional states and "
                             f"actions, this buffer holds ({self.obs_dim}, {self.act_dim})")
        self.add({k: torch.as_tensor(v) for k, v in rows.items()})


__all__ = ["ModelReplayBuffer"]
