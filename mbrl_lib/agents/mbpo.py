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
* :class:`~mbrl_lib.data.ModelReplayBuffer`: a torch-side FIFO of model transitions (in
  :mod:`mbrl_lib.data`, beside the real data's buffer, with the same interface);
* :func:`mixed_batch`: a SAC batch drawn from real and model data.

The whole procedure, with these pieces in order, reads top to bottom in
:meth:`mbrl_lib.algorithms.mbpo.MBPO.iteration`.

The assignment (CS285 HW4, Problem 6) reads the rollout length k as the switch between three
algorithms (:data:`ROLLOUT_LENGTHS`): k = 0 is model-free SAC (no model data; the model is not
even needed), k = 1 is Dyna-style (single-step model rollouts), k = 10 is MBPO.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np
import torch
from torch import Tensor

from mbrl_lib.data.batch import FIELDS, Batch
from mbrl_lib.data.model_buffer import ModelReplayBuffer
from mbrl_lib.planning.imagination import EnsembleModel, RewardTask

__all__ = [
    "FIELDS",
    "ROLLOUT_LENGTHS",
    "ModelReplayBuffer",
    "branch_rollouts",
    "mixed_batch",
]

ROLLOUT_LENGTHS: dict[str, int] = {"sac": 0, "dyna": 1, "mbpo": 10}
"""The assignment's three settings as model rollout lengths k: model-free SAC, Dyna-style, MBPO."""


def _empty(obs_dim: int, act_dim: int, device: torch.device | str | None, dtype: torch.dtype) -> Batch:
    return Batch(torch.zeros(0, obs_dim, device=device, dtype=dtype), torch.zeros(0, act_dim, device=device, dtype=dtype),
                 torch.zeros(0, device=device, dtype=dtype), torch.zeros(0, obs_dim, device=device, dtype=dtype),
                 torch.zeros(0, device=device, dtype=torch.bool))


def _mean_member_step(
    model: EnsembleModel, obs: Tensor, act: Tensor, sample: bool, generator: torch.Generator | None
) -> Tensor:
    """Next states (n, obs_dim): the mean over the ensemble's members of their predictions (each
    member sees every row; E times the work of :func:`_random_member_step`)."""
    num_members = int(model.ensemble_size)
    pred = model.predict_members(obs.unsqueeze(0).expand(num_members, *obs.shape),
                                 act.unsqueeze(0).expand(num_members, *act.shape), sample=sample,
                                 generator=generator)
    elites = _elites(model)
    return pred.mean(dim=0) if elites is None else pred[elites].mean(dim=0)


def _elites(model: EnsembleModel) -> list[int] | None:
    """The model's elite members where it has chosen some (``DynamicsModel.set_elites``), None
    where every member is one (or the model knows no elites)."""
    elites = getattr(model, "elite_indices", None)
    if elites is None or len(elites) == int(model.ensemble_size):
        return None
    return list(elites)


def _random_member_step(
    model: EnsembleModel, obs: Tensor, act: Tensor, sample: bool, generator: torch.Generator | None
) -> Tensor:
    """Next states (n, obs_dim), each row predicted by a uniformly random ensemble member.

    MBPO picks one member per rollout and step. Instead of running every member on every row
    and keeping one answer (E times the work), the rows are dealt at random into E equal groups
    of M = ceil(n / E) slots and group e goes through member e: ONE ``predict_members`` call with
    inputs (E, M, ...), about the work of a single model on n rows. Each row's slot is uniform
    over the E * M slots, so its member is uniform over the E members; unused slots (at most
    E - 1) carry a copy of row 0 and their predictions are dropped. Where the model has elites
    (``DynamicsModel.set_elites``), the rows are dealt to the elites only, as MBPO draws a random
    elite.
    """
    n, obs_dim = obs.shape
    num_members = int(model.ensemble_size)
    elites = _elites(model)
    drawn = num_members if elites is None else len(elites)      # the members rows are dealt to
    per_member = -(-n // drawn)
    total = per_member * drawn
    slots = torch.randperm(total, generator=generator, device=obs.device)[:n]  # slot of each row
    source = torch.zeros(total, dtype=torch.long, device=obs.device)
    source[slots] = torch.arange(n, device=obs.device)  # the row feeding each slot
    obs_in = obs[source].reshape(drawn, per_member, obs_dim)
    act_in = act[source].reshape(drawn, per_member, act.shape[-1])
    if elites is not None:
        # every member runs (one batched call); those that are not elites get copies of row 0,
        # and their predictions are dropped
        full_obs = obs[:1].expand(num_members * per_member, obs_dim).reshape(num_members, per_member, obs_dim).clone()
        full_act = act[:1].expand(num_members * per_member, act.shape[-1]).reshape(num_members, per_member, -1).clone()
        full_obs[elites], full_act[elites] = obs_in, act_in
        obs_in, act_in = full_obs, full_act
    pred = model.predict_members(obs_in, act_in, sample=sample, generator=generator)
    if pred.shape != (num_members, per_member, obs_dim):
        raise ValueError(
            f"branch_rollouts: model.predict_members returned shape {tuple(pred.shape)}, expected "
            f"{(num_members, per_member, obs_dim)}"
        )
    if elites is not None:
        pred = pred[elites]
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
) -> Batch:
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
    steps: list[Batch] = []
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
        steps.append(Batch(obs, act, rew, next_obs, term))
        obs = next_obs[~term]  # terminated (and diverged) rollouts stop here
    if not steps:
        return _empty(int(obs.shape[1]), int(act_dim or 0), obs.device, dtype)
    return Batch.concat(steps)


def mixed_batch(
    real_buffer: Any,
    model_buffer: ModelReplayBuffer | None,
    batch_size: int,
    real_ratio: float,
    rng: np.random.Generator,
    generator: torch.Generator | None = None,
    device: str | torch.device | None = None,
) -> Batch:
    """A SAC batch: ``round(real_ratio * batch_size)`` real transitions, the rest from the model.

    When the model buffer is None or empty the whole batch is real (so k = 0 is plain SAC).

    Args:
        real_buffer: the real data (a :class:`~mbrl_lib.data.batch.TransitionBuffer`:
            ``mbrl_lib.data.ReplayBuffer``).
        model_buffer: model data (:class:`ModelReplayBuffer`) or None.
        batch_size: transitions in the batch (>= 1).
        real_ratio: fraction of real data, in [0, 1] (MBPO uses 0.05).
        rng: numpy generator for the real buffer (and for the model buffer if ``generator`` is None).
        generator: torch generator for the model buffer (on its device).
        device: where the batch goes; default the model buffer's device, else cpu.

    Returns:
        a :class:`~mbrl_lib.data.Batch` of tensors: real rows first, then model rows; obs
        (batch_size, obs_dim), act, rew (batch_size,), next_obs, terminated (batch_size,) bool.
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
        parts.append(Batch.of(real_buffer.sample(n_real, rng)).to_torch(device))
    if n_model > 0:
        assert model_buffer is not None
        parts.append(Batch.of(model_buffer.sample(n_model, generator if generator is not None else rng)).to_torch(device))
    if len(parts) == 1:
        return parts[0]
    return Batch.concat(parts)
