"""MBPO: short model rollouts branched from real states feed a SAC agent.

Janner et al. 2019, "When to Trust Your Model: Model-Based Policy Optimization", arXiv:1906.08253.
Algorithm 2 of that paper, one environment step at a time::

    collect real steps with the current SAC policy into D_env
    every so often: train the dynamics ensemble on D_env
    for each SAC update:
        branch rollouts: sample states from D_env, roll the policy out k steps in the model
        add the model transitions to D_model
        update SAC on a batch mixing D_env (fraction ``real_ratio``) and D_model

This module holds the pieces of the inner loop; the outer loop (when to collect, when to fit the
model) lives in ``mbrl_lib.experiments``:

* :func:`branch_rollouts`: B rollouts of length k at once through the ensemble;
* :class:`ModelReplayBuffer`: a torch-side FIFO of model transitions;
* :func:`mixed_batch`: a SAC batch drawn from real and model data.

The whole procedure, with these pieces in order, reads top to bottom in
:meth:`mbrl_lib.algorithms.mbpo.MBPO.iteration`.

The assignment (CS285 HW4, Problem 6) reads the rollout length k as the switch between three
algorithms (:data:`ROLLOUT_LENGTHS`): k = 0 is model-free SAC (no model data; the model is not
even needed), k = 1 is Dyna-style (single-step model rollouts), k = 10 is MBPO.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import Tensor

from mbrl_lib.data import storage
from mbrl_lib.planning.imagination import EnsembleModel, RewardTask

__all__ = [
    "FIELDS",
    "ROLLOUT_LENGTHS",
    "ModelReplayBuffer",
    "branch_rollouts",
    "mixed_batch",
]

FIELDS = ("obs", "act", "rew", "next_obs", "terminated")

ROLLOUT_LENGTHS: dict[str, int] = {"sac": 0, "dyna": 1, "mbpo": 10}
"""The assignment's three settings as model rollout lengths k: model-free SAC, Dyna-style, MBPO."""


def _empty(obs_dim: int, act_dim: int, device: torch.device | str | None, dtype: torch.dtype) -> dict[str, Tensor]:
    return {
        "obs": torch.zeros(0, obs_dim, device=device, dtype=dtype),
        "act": torch.zeros(0, act_dim, device=device, dtype=dtype),
        "rew": torch.zeros(0, device=device, dtype=dtype),
        "next_obs": torch.zeros(0, obs_dim, device=device, dtype=dtype),
        "terminated": torch.zeros(0, device=device, dtype=torch.bool),
    }


def _mean_member_step(
    model: EnsembleModel, obs: Tensor, act: Tensor, sample: bool, generator: torch.Generator | None
) -> Tensor:
    """Next states (n, obs_dim): the mean over the ensemble's members of their predictions (each
    member sees every row; E times the work of :func:`_random_member_step`)."""
    num_members = int(model.ensemble_size)
    pred = model.predict_members(obs.unsqueeze(0).expand(num_members, *obs.shape),
                                 act.unsqueeze(0).expand(num_members, *act.shape), sample=sample,
                                 generator=generator)
    return pred.mean(dim=0)


def _random_member_step(
    model: EnsembleModel, obs: Tensor, act: Tensor, sample: bool, generator: torch.Generator | None
) -> Tensor:
    """Next states (n, obs_dim), each row predicted by a uniformly random ensemble member.

    MBPO picks one member per rollout and step. Instead of running every member on every row
    and keeping one answer (E times the work), the rows are dealt at random into E equal groups
    of M = ceil(n / E) slots and group e goes through member e: ONE ``predict_members`` call with
    inputs (E, M, ...), about the work of a single model on n rows. Each row's slot is uniform
    over the E * M slots, so its member is uniform over the E members; unused slots (at most
    E - 1) carry a copy of row 0 and their predictions are dropped.
    """
    n, obs_dim = obs.shape
    num_members = int(model.ensemble_size)
    per_member = -(-n // num_members)
    total = per_member * num_members
    slots = torch.randperm(total, generator=generator, device=obs.device)[:n]  # slot of each row
    source = torch.zeros(total, dtype=torch.long, device=obs.device)
    source[slots] = torch.arange(n, device=obs.device)  # the row feeding each slot
    pred = model.predict_members(
        obs[source].reshape(num_members, per_member, obs_dim),
        act[source].reshape(num_members, per_member, act.shape[-1]),
        sample=sample,
        generator=generator,
    )
    if pred.shape != (num_members, per_member, obs_dim):
        raise ValueError(
            f"branch_rollouts: model.predict_members returned shape {tuple(pred.shape)}, expected "
            f"{(num_members, per_member, obs_dim)}"
        )
    return pred.reshape(total, obs_dim)[slots]


@torch.no_grad()
def branch_rollouts(
    model: EnsembleModel,
    task: RewardTask,
    actor_fn: Callable[[Tensor], Tensor],
    start_obs: Tensor,
    length: int,
    generator: torch.Generator | None = None,
    sample: bool = True,
    report: dict[str, int] | None = None,
    member: str = "random",
) -> dict[str, Tensor]:
    """Roll the current policy out through the learned model from B start states, all at once.

    At every step: ``a = actor_fn(s)``; ``s' = f_e(s, a)`` with a fresh uniformly random ensemble
    member e per rollout (one batched call, see :func:`_random_member_step`), or, with
    ``member="mean"``, ``s'`` the mean of every member's prediction (the second assignment's
    reference code); ``r`` and
    ``terminated`` from the task's batched functions. A rollout whose transition is terminal is
    kept up to and including that transition (stored with ``terminated=True``) and then stopped;
    the others go on, so the result holds ``B * length`` transitions when nothing terminates and
    fewer otherwise.

    Args:
        model: a dynamics ensemble with ``ensemble_size`` and ``predict_members`` (the
            ``mbrl_lib.models.DynamicsModel`` interface).
        task: reward/termination functions, batched over leading axes (``TaskFunctions``).
        actor_fn: maps observations (n, obs_dim) to environment-scale actions (n, act_dim),
            e.g. ``SACAgent.act_tensor``.
        start_obs: (B, obs_dim) branch points, typically sampled from the real replay buffer.
        length: rollout length k >= 0; 0 returns an empty result.
        generator: torch generator for the member choice and the model's sampling noise.
        sample: draw next states from a Gaussian model's predicted distribution (MBPO does);
            False uses its mean. Deterministic models ignore it.
        report: if given, ``report["nonfinite_dropped"]`` counts the transitions whose next
            state or reward was NaN or infinite. Such a transition is never returned (it would
            poison the agent's buffer) and its rollout stops there.
        member: ``"random"`` (MBPO's paper: a random member per rollout and step) or ``"mean"``
            (the members' mean prediction).

    Returns:
        dict of tensors, N <= B * length rows ordered step by step (all step-0 transitions,
        then all surviving step-1 transitions, ...): obs (N, obs_dim), act (N, act_dim),
        rew (N,), next_obs (N, obs_dim), terminated (N,) bool.
    """
    if isinstance(length, bool) or not isinstance(length, (int, np.integer)) or length < 0:
        raise ValueError(f"branch_rollouts: length must be an int >= 0, got {length!r}")
    if member not in ("random", "mean"):
        raise ValueError(f"branch_rollouts: member must be 'random' or 'mean', got {member!r}")
    device = getattr(model, "device", None)
    dtype = getattr(model, "dtype", torch.float32)
    obs = torch.as_tensor(start_obs, device=device, dtype=dtype)
    obs_dim = getattr(model, "obs_dim", obs.shape[-1] if obs.dim() == 2 else None)
    if obs.dim() != 2 or obs.shape[1] != obs_dim:
        raise ValueError(f"branch_rollouts: start_obs must have shape (B, {obs_dim}), got {tuple(obs.shape)}")
    act_dim = getattr(model, "act_dim", None)
    steps: list[dict[str, Tensor]] = []
    for _ in range(int(length)):
        if obs.shape[0] == 0:
            break
        act = torch.as_tensor(actor_fn(obs), device=obs.device, dtype=dtype)
        if act.dim() != 2 or act.shape[0] != obs.shape[0] or (act_dim is not None and act.shape[1] != act_dim):
            raise ValueError(
                f"branch_rollouts: actor_fn must return shape ({obs.shape[0]}, act_dim), got {tuple(act.shape)}"
            )
        act_dim = act.shape[1]
        if member == "mean":
            next_obs = _mean_member_step(model, obs, act, sample, generator)
        else:
            next_obs = _random_member_step(model, obs, act, sample, generator)
        rew = task.reward(obs, act, next_obs).to(dtype)
        term = task.terminated(obs, act, next_obs).to(torch.bool)
        if rew.shape != (obs.shape[0],) or term.shape != (obs.shape[0],):
            raise ValueError(
                f"branch_rollouts: task.reward / task.terminated must return shape ({obs.shape[0]},), "
                f"got {tuple(rew.shape)} and {tuple(term.shape)}"
            )
        finite = torch.isfinite(next_obs).all(dim=1) & torch.isfinite(rew)
        if not bool(finite.all()):
            if report is not None:
                report["nonfinite_dropped"] = report.get("nonfinite_dropped", 0) + int((~finite).sum())
            obs, act, rew, next_obs, term = obs[finite], act[finite], rew[finite], next_obs[finite], term[finite]
        steps.append({"obs": obs, "act": act, "rew": rew, "next_obs": next_obs, "terminated": term})
        obs = next_obs[~term]  # terminated (and diverged) rollouts stop here
    if not steps:
        return _empty(int(obs.shape[1]), int(act_dim or 0), obs.device, dtype)
    return {k: torch.cat([s[k] for s in steps]) for k in FIELDS}


class ModelReplayBuffer:
    """A FIFO of model-generated transitions kept as torch tensors on ``device``.

    Same fields as ``mbrl_lib.data.ReplayBuffer`` (obs (N, obs_dim), act (N, act_dim), rew (N,),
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

    def add(self, transitions: dict[str, Tensor]) -> None:
        """Append N transitions (a dict with the five fields, e.g. from :func:`branch_rollouts`).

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

    def sample(
        self, batch_size: int, rng: np.random.Generator | torch.Generator | None = None
    ) -> dict[str, Tensor]:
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
        return {k: getattr(self, k)[idx] for k in FIELDS}

    def all(self) -> dict[str, Tensor]:
        """The stored transitions, oldest first (copies)."""
        if self._size < self.capacity:
            order = torch.arange(self._size, device=self.device)
        else:
            order = (self._next + torch.arange(self.capacity, device=self.device)) % self.capacity
        return {k: getattr(self, k)[order] for k in FIELDS}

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


def _to_torch(batch: dict[str, Any], device: torch.device) -> dict[str, Tensor]:
    out = {}
    for k in FIELDS:
        v = torch.as_tensor(batch[k], device=device)
        out[k] = v.to(torch.bool) if k == "terminated" else v.to(torch.float32)
    return out


def mixed_batch(
    real_buffer: Any,
    model_buffer: ModelReplayBuffer | None,
    batch_size: int,
    real_ratio: float,
    rng: np.random.Generator,
    generator: torch.Generator | None = None,
    device: str | torch.device | None = None,
) -> dict[str, Tensor]:
    """A SAC batch: ``round(real_ratio * batch_size)`` real transitions, the rest from the model.

    When the model buffer is None or empty the whole batch is real (so k = 0 is plain SAC).

    Args:
        real_buffer: the real data, anything with ``sample(n, rng) -> dict`` and ``len``
            (``mbrl_lib.data.ReplayBuffer``).
        model_buffer: model data (:class:`ModelReplayBuffer`) or None.
        batch_size: transitions in the batch (>= 1).
        real_ratio: fraction of real data, in [0, 1] (MBPO uses 0.05).
        rng: numpy generator for the real buffer (and for the model buffer if ``generator`` is None).
        generator: torch generator for the model buffer (on its device).
        device: where the batch goes; default the model buffer's device, else cpu.

    Returns:
        dict of tensors: real rows first, then model rows; obs (batch_size, obs_dim), act,
        rew (batch_size,), next_obs, terminated (batch_size,) bool.
    """
    if isinstance(batch_size, bool) or not isinstance(batch_size, (int, np.integer)) or batch_size < 1:
        raise ValueError(f"mixed_batch: batch_size must be an int >= 1, got {batch_size!r}")
    if not 0.0 <= float(real_ratio) <= 1.0:
        raise ValueError(f"mixed_batch: real_ratio must be in [0, 1], got {real_ratio!r}")
    if device is None:
        device = model_buffer.device if model_buffer is not None else "cpu"
    device = torch.device(device)
    have_model = model_buffer is not None and len(model_buffer) > 0
    n_real = int(round(float(real_ratio) * batch_size)) if have_model else int(batch_size)
    n_model = int(batch_size) - n_real
    parts = []
    if n_real > 0:
        if len(real_buffer) == 0:
            raise ValueError("mixed_batch: the real buffer is empty; collect real transitions first")
        parts.append(_to_torch(real_buffer.sample(n_real, rng), device))
    if n_model > 0:
        assert model_buffer is not None
        parts.append(_to_torch(model_buffer.sample(n_model, generator if generator is not None else rng), device))
    if len(parts) == 1:
        return parts[0]
    return {k: torch.cat([p[k] for p in parts]) for k in FIELDS}
