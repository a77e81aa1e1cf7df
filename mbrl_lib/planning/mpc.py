"""Model-predictive control: re-plan at every step, execute the first action (section 3.2)."""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from torch import Tensor

from mbrl_lib.planning.base import Planner
from mbrl_lib.planning.imagination import (
    PROPAGATIONS,
    ChunkSize,
    EnsembleModel,
    ImaginedReturn,
    Propagation,
    RewardTask,
)

__all__ = ["MPCPolicy"]

_PLANNING_DTYPES = (torch.float32, torch.bfloat16, torch.float16, torch.float64, torch.qint8)


class MPCPolicy:
    """A policy for a vector of environments that plans with a learned model at every step.

    ``policy(obs)`` maps numpy observations (n_envs, obs_dim) to numpy actions
    (n_envs, act_dim): ONE planner call optimizes the action sequences of all n_envs
    episodes at once (the planner's P = n_envs), against the imagined return
    :func:`~mbrl_lib.planning.imagine_returns` under ``model`` and ``task``; the first
    action of each plan is executed and everything is re-planned at the next call.

    Args:
        model: dynamics model (``predict_members``, ``ensemble_size``, ``obs_dim``,
            ``act_dim``, optionally ``device`` and ``set_inference_dtype``).
        task: batched torch ``reward`` / ``terminated`` (``mbrl_lib.envs.get_task``).
        planner: a :class:`~mbrl_lib.planning.RandomShooting` or
            :class:`~mbrl_lib.planning.CEM` (its own ``objective`` is not used).
        propagation, num_particles, discount, sample, chunk_size: passed to
            :func:`~mbrl_lib.planning.imagine_returns`.
        device: where planning runs (default: ``model.device``, else CPU).
        dtype: dtype of observations and action sequences in planning (float32).
        inference_dtype: matmul dtype of the model forwards during planning, e.g.
            ``torch.bfloat16`` (AMX / tensor cores). Set on the model with
            ``model.set_inference_dtype`` for the duration of each call and restored
            afterwards; returns are still accumulated in float32. None: leave the model as
            it is.
        seed: seed of the imagination generator (ts1 permutations, Gaussian sampling);
            the planner's sampling is seeded by the planner's own seed.

    The call runs under ``torch.inference_mode()``. Actions are returned as float32
    within the planner's bounds; a 1-D observation (obs_dim,) gives a 1-D action.
    """

    def __init__(
        self,
        model: EnsembleModel,
        task: RewardTask,
        planner: Planner,
        *,
        propagation: Propagation = "expectation",
        num_particles: int = 1,
        discount: float = 1.0,
        sample: bool | None = None,
        device: str | torch.device | None = None,
        dtype: torch.dtype = torch.float32,
        inference_dtype: torch.dtype | None = None,
        seed: int | None = None,
        chunk_size: ChunkSize = "auto",
    ) -> None:
        if not isinstance(planner, Planner):
            raise TypeError(f"planner must be a Planner (RandomShooting, CEM), got {type(planner).__name__}")
        if propagation not in PROPAGATIONS:
            raise ValueError(f"propagation must be one of {PROPAGATIONS}, got {propagation!r}")
        for name, dim in (("model", getattr(model, "act_dim", None)), ("task", getattr(task, "act_dim", None))):
            if dim is not None and int(dim) != planner.act_dim:
                raise ValueError(
                    f"{name}.act_dim={dim} does not match the planner's act_dim={planner.act_dim} "
                    "(length of act_low/act_high)"
                )
        task_obs = getattr(task, "obs_dim", None)
        if task_obs is not None and int(task_obs) != int(model.obs_dim):
            raise ValueError(f"task.obs_dim={task_obs} does not match model.obs_dim={model.obs_dim}")
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"dtype must be torch.float32 or torch.float64, got {dtype}")
        if inference_dtype is not None:
            if inference_dtype not in _PLANNING_DTYPES:
                raise ValueError(f"inference_dtype must be one of {_PLANNING_DTYPES} or None, got {inference_dtype}")
            if not hasattr(model, "set_inference_dtype"):
                raise TypeError("inference_dtype needs a model with set_inference_dtype(dtype)")
        if device is None:
            device = getattr(model, "device", "cpu")
        self.device = torch.device(device)
        self.dtype = dtype
        self.inference_dtype = inference_dtype
        self.model = model
        self.task = task
        self.planner = planner
        generator = torch.Generator(device=self.device)
        if seed is not None:
            generator.manual_seed(int(seed))
        else:
            generator.seed()
        self.objective = ImaginedReturn(
            model,
            task,
            propagation=propagation,
            num_particles=num_particles,
            discount=discount,
            generator=generator,
            sample=sample,
            chunk_size=chunk_size,
        )
        self.obs_dim = int(model.obs_dim)
        self.act_dim = planner.act_dim

    def plan(self, obs: Tensor, active: Tensor | np.ndarray | None = None) -> Tensor:
        """Tensor version: obs (P, obs_dim) on ``device`` -> actions (P, act_dim).

        ``active`` (P,) bool: imagine only these episodes (see :meth:`Planner.plan`).
        """
        previous = None
        if self.inference_dtype is not None:
            previous = getattr(self.model, "inference_dtype", None)
            self.model.set_inference_dtype(self.inference_dtype)  # type: ignore[attr-defined]
        try:
            with torch.inference_mode():
                return self.planner.plan(obs, self.objective, active=active)
        finally:
            if previous is not None and previous != self.inference_dtype:
                self.model.set_inference_dtype(previous)  # type: ignore[attr-defined]

    def __call__(self, obs: np.ndarray | Any, active: np.ndarray | None = None) -> np.ndarray:
        """obs (n_envs, obs_dim) or (obs_dim,) numpy -> float32 actions (n_envs, act_dim) / (act_dim,).

        ``active`` (n_envs,) bool, optional: the environments whose actions are used.
        :func:`~mbrl_lib.data.collect_episodes` passes it, so environments that only idle
        until the others finish cost no imagination; their actions are valid but unplanned.
        With the default ``expectation`` propagation the active episodes get exactly the
        actions they would get without the mask (TS1/TS-inf and Gaussian sampling draw
        their randomness per imagined row, so there the stream changes with the mask).
        """
        arr = np.asarray(obs)
        single = arr.ndim == 1
        if single:
            arr = arr[None]
        if arr.ndim != 2 or arr.shape[1] != self.obs_dim:
            raise ValueError(
                f"obs must have shape (n_envs, {self.obs_dim}) or ({self.obs_dim},), got {np.shape(obs)}"
            )
        if not np.issubdtype(arr.dtype, np.number):
            raise TypeError(f"obs must be numeric, got dtype {arr.dtype}")
        with torch.inference_mode():
            x = torch.as_tensor(arr, dtype=self.dtype, device=self.device)
            act = self.plan(x, None if active is None or single else active)
            out = act.to(device="cpu", dtype=torch.float32).numpy()
        return out[0] if single else out

    def reset(self, mask: np.ndarray | Tensor | None = None) -> None:
        """Forget warm-start plans of the environments where ``mask`` (n_envs,) is True (all if None)."""
        self.planner.reset(mask)

    def __repr__(self) -> str:
        return (
            f"MPCPolicy(planner={self.planner!r}, propagation={self.objective.propagation!r}, "
            f"num_particles={self.objective.num_particles}, device={self.device}, "
            f"inference_dtype={self.inference_dtype})"
        )
