"""One typed batch of transitions, and the interface every replay buffer offers.

A :class:`Batch` holds N transitions (s, a, r, s', terminated) as numpy arrays (the real data)
or torch tensors (model rollouts, SAC's input): ``obs (N, obs_dim)``, ``act (N, act_dim)``,
``rew (N,)``, ``next_obs (N, obs_dim)``, ``terminated (N,)`` bool. It is also a read-only
mapping from those field names, so ``batch["obs"]`` and ``dict(batch)`` work as they did when
batches were plain dicts.

>>> import numpy as np
>>> b = Batch(np.zeros((3, 2)), np.ones((3, 1)), np.zeros(3), np.ones((3, 2)), np.zeros(3, bool))
>>> b.size, b.act.shape, b["act"].shape, sorted(b) == sorted(FIELDS)
(3, (3, 1), (3, 1), True)
"""

from __future__ import annotations

from collections.abc import Iterator, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from torch import Tensor

FIELDS = ("obs", "act", "rew", "next_obs", "terminated")


@dataclass(frozen=True)
class Batch(Mapping[str, Any]):
    """N transitions, every field of the same length N (numpy arrays or torch tensors)."""

    obs: Any
    act: Any
    rew: Any
    next_obs: Any
    terminated: Any

    @classmethod
    def of(cls, data: Mapping[str, Any], where: str = "batch") -> Batch:
        """A batch from any mapping with the five fields (a :class:`Batch` is returned as it is)."""
        if isinstance(data, Batch):
            return data
        missing = [k for k in FIELDS if k not in data]
        if missing:
            raise ValueError(f"{where} is missing {missing}; needs {', '.join(FIELDS)}")
        return cls(*(data[k] for k in FIELDS))

    def __getitem__(self, key: str) -> Any:
        if key not in FIELDS:
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self) -> Iterator[str]:
        return iter(FIELDS)

    def __len__(self) -> int:
        return len(FIELDS)

    @property
    def size(self) -> int:
        """N, the number of transitions."""
        return int(self.obs.shape[0])

    def to_torch(self, device: torch.device | str) -> Batch:
        """The batch as torch tensors on ``device``: float32, ``terminated`` bool."""
        return Batch(*(torch.as_tensor(getattr(self, k), device=device).to(
            torch.bool if k == "terminated" else torch.float32) for k in FIELDS))

    @staticmethod
    def concat(batches: Sequence[Batch]) -> Batch:
        """The transitions of ``batches`` one after another (all numpy or all torch)."""
        if len(batches) == 1:
            return batches[0]
        torch_side = isinstance(batches[0].obs, Tensor)
        join = torch.cat if torch_side else np.concatenate
        return Batch(*(join([b[k] for b in batches]) for k in FIELDS))

    def check(self, obs_dim: int, act_dim: int, where: str = "batch") -> Batch:
        """Raise ValueError, naming the field and shapes, unless the fields are ``obs (N, obs_dim)``,
        ``act (N, act_dim)``, ``rew (N,)``, ``next_obs (N, obs_dim)``, ``terminated (N,)``."""
        n = self.size
        for k, shape in (("obs", (n, obs_dim)), ("act", (n, act_dim)), ("rew", (n,)),
                         ("next_obs", (n, obs_dim)), ("terminated", (n,))):
            if tuple(getattr(self, k).shape) != shape:
                raise ValueError(f"{where}: {k} must have shape {shape}, got {tuple(getattr(self, k).shape)}")
        return self


class TransitionBuffer(Protocol):
    """What every replay buffer offers (:class:`~mbrl_lib.data.ReplayBuffer`, numpy, for real
    data; :class:`~mbrl_lib.data.ModelReplayBuffer`, torch, for model rollouts)."""

    obs_dim: int
    act_dim: int
    capacity: int

    def __len__(self) -> int:
        """Transitions stored."""

    def add(self, batch: Mapping[str, Any]) -> None:
        """Append N transitions (a :class:`Batch` or a mapping with the five fields); the oldest
        are overwritten once the buffer is full."""

    def sample(self, batch_size: int, rng: Any) -> Batch:
        """``batch_size`` transitions drawn uniformly with replacement."""

    def all(self) -> Batch:
        """Copies of the stored transitions, oldest first."""

    def save(self, path: str | Path) -> None:
        """Write the stored transitions to ``path`` (:mod:`mbrl_lib.data.storage`)."""


__all__ = ["FIELDS", "Batch", "TransitionBuffer"]
