"""The replay buffer of real transitions (s, a, r, s', terminated): a numpy ring.

The buffer is the data set D of Algorithm 1: every transition the agent has seen,
oldest overwritten first once ``capacity`` is reached.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from mbrl_lib.data import storage
from mbrl_lib.data.batch import FIELDS, Batch


class ReplayBuffer:
    """Fixed-capacity FIFO store of transitions.

    Arrays (``N`` = stored transitions, oldest first in :meth:`all`):
        obs (N, obs_dim) float32, act (N, act_dim) float32, rew (N,) float32,
        next_obs (N, obs_dim) float32, terminated (N,) bool.

    Example:
        >>> import numpy as np
        >>> buf = ReplayBuffer(obs_dim=2, act_dim=1, capacity=10)
        >>> buf.add_batch(np.zeros((3, 2)), np.ones((3, 1)), np.zeros(3), np.ones((3, 2)), np.zeros(3, bool))
        >>> len(buf), buf.sample(2, np.random.default_rng(0))["act"].shape
        (3, (2, 1))
    """

    def __init__(self, obs_dim: int, act_dim: int, capacity: int) -> None:
        for name, value in (("obs_dim", obs_dim), ("act_dim", act_dim), ("capacity", capacity)):
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"ReplayBuffer: {name} must be a positive integer, got {value!r}")
        self.obs_dim, self.act_dim, self.capacity = int(obs_dim), int(act_dim), int(capacity)
        self.obs = np.zeros((capacity, obs_dim), np.float32)
        self.act = np.zeros((capacity, act_dim), np.float32)
        self.rew = np.zeros(capacity, np.float32)
        self.next_obs = np.zeros((capacity, obs_dim), np.float32)
        self.terminated = np.zeros(capacity, bool)
        self._next = 0  # index the next transition is written to
        self._size = 0

    def __len__(self) -> int:
        return self._size

    def _check(self, name: str, array: np.ndarray, width: int | None, n: int | None) -> np.ndarray:
        array = np.asarray(array)
        expected = (n,) if width is None else (n, width)
        if array.ndim != len(expected) or (n is not None and array.shape[0] != n) or (
            width is not None and array.shape[1] != width
        ):
            shape = ("N",) if width is None else ("N", width)
            raise ValueError(
                f"ReplayBuffer.add_batch: {name} must have shape {shape} with the same N as obs, "
                f"got {array.shape}"
            )
        return array

    def add_batch(self, obs, act, rew, next_obs, terminated) -> None:
        """Append N transitions; arrays as in the class docstring (any float dtype)."""
        obs = np.asarray(obs)
        if obs.ndim != 2 or obs.shape[1] != self.obs_dim:
            raise ValueError(
                f"ReplayBuffer.add_batch: obs must have shape (N, {self.obs_dim}), got {obs.shape}"
            )
        n = obs.shape[0]
        act = self._check("act", act, self.act_dim, n)
        rew = self._check("rew", rew, None, n)
        next_obs = self._check("next_obs", next_obs, self.obs_dim, n)
        terminated = self._check("terminated", terminated, None, n)
        if n > self.capacity:  # only the newest `capacity` transitions survive
            obs, act, rew, next_obs, terminated = (
                x[-self.capacity :] for x in (obs, act, rew, next_obs, terminated)
            )
            n = self.capacity
        idx = (self._next + np.arange(n)) % self.capacity
        self.obs[idx], self.act[idx], self.rew[idx] = obs, act, rew
        self.next_obs[idx], self.terminated[idx] = next_obs, terminated
        self._next = int((self._next + n) % self.capacity)
        self._size = min(self._size + n, self.capacity)

    def add(self, batch: Mapping[str, Any]) -> None:
        """Append N transitions: a :class:`~mbrl_lib.data.batch.Batch` or a mapping with the
        five fields (the interface every buffer offers)."""
        batch = Batch.of(batch, "ReplayBuffer.add")
        self.add_batch(*(batch[f] for f in FIELDS))

    def add_trajectory(self, trajectory: dict) -> None:
        """Append one trajectory: a dict with the five fields, each of length T."""
        missing = [f for f in FIELDS if f not in trajectory]
        if missing:
            raise ValueError(f"ReplayBuffer.add_trajectory: missing fields {missing}; need {FIELDS}")
        self.add_batch(*(trajectory[f] for f in FIELDS))

    def _order(self) -> np.ndarray:
        """Indices of the stored transitions, oldest first."""
        if self._size < self.capacity:
            return np.arange(self._size)
        return (self._next + np.arange(self.capacity)) % self.capacity

    def all(self) -> Batch:
        """Copies of the stored transitions, oldest first."""
        order = self._order()
        return Batch(*(getattr(self, f)[order] for f in FIELDS))

    def sample(self, batch_size: int, rng: np.random.Generator) -> Batch:
        """``batch_size`` transitions drawn uniformly with replacement."""
        if self._size == 0:
            raise ValueError("ReplayBuffer.sample: the buffer is empty; add transitions first")
        if batch_size < 1:
            raise ValueError(f"ReplayBuffer.sample: batch_size must be >= 1, got {batch_size}")
        idx = rng.integers(0, self._size, size=batch_size)
        if self._size == self.capacity:
            idx = (self._next + idx) % self.capacity
        return Batch(*(getattr(self, f)[idx] for f in FIELDS))

    def save(self, path: str | Path) -> None:
        """Write the stored transitions (oldest first) to an ``.npz`` file, each state once
        (:mod:`mbrl_lib.data.storage`: about half the bytes of storing ``next_obs`` too)."""
        storage.write(path, dict(self.all()), meta=np.array([self.obs_dim, self.act_dim, self.capacity]))

    @classmethod
    def load(cls, path: str | Path) -> ReplayBuffer:
        """Read a buffer written by :meth:`save` (also one written before the storage layout
        of :mod:`mbrl_lib.data.storage`), bit for bit."""
        path = Path(path)
        if not path.exists():
            raise FileNotFoundError(f"ReplayBuffer.load: no buffer file at {path}")
        rows, meta = storage.read(path)
        obs_dim, act_dim, capacity = (int(x) for x in meta)
        buf = cls(obs_dim, act_dim, capacity)
        if len(rows["obs"]):
            buf.add_batch(*(rows[f] for f in FIELDS))
        return buf
