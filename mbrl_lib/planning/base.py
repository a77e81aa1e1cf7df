"""Shared machinery of the sampling-based planners: bounds, seeding, warm-start memory.

A planner optimizes H-step action sequences for P parallel episodes at once against an
*objective* ``objective(start_obs (P, obs_dim), actions (P, K, H, act_dim)) -> (P, K)``
(higher is better), usually :class:`mbrl_lib.planning.ImaginedReturn`, i.e. the
imagined return of each candidate under a learned model (eq. 8 of the assignment).
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from typing import Any, ClassVar

import numpy as np
import torch
from torch import Tensor

from mbrl_lib.errors import NumericalError
from mbrl_lib.planning.checks import as_bound, check_int

__all__ = ["Objective", "Planner"]

Objective = Callable[[Tensor, Tensor], Tensor]
"""``objective(start_obs (P, obs_dim), actions (P, K, H, act_dim)) -> returns (P, K)``."""


class Planner(ABC):
    """Base class: a sampling-based optimizer of action sequences within box bounds.

    A subclass takes its own arguments and hands every argument below it does not use on
    through ``**shared`` (it never restates them, nor their checks). To be built from an
    experiment config it is registered by name (:func:`mbrl_lib.planning.registry.register_planner`)
    and declares its config keys (:attr:`Settings`) and how they become its arguments
    (:meth:`from_config`).

    Args:
        num_sequences: K, candidate sequences evaluated per episode (per iteration).
        horizon: H, actions per sequence.
        act_low, act_high: (act_dim,) box bounds of the actions.
        warm_start: keep each episode's previous plan, shifted by one step, as a starting
            point for the next call (see the subclasses for how it is used).
        objective: default objective for :meth:`plan` (MPCPolicy passes its own).
        seed: seed of the planner's own torch.Generator (created on the device of the
            first ``start_obs``); same seed -> same actions. None: a random seed.
        generator: use this torch.Generator instead (must live on start_obs' device).
    """

    name: ClassVar[str] = ""
    """The config's ``mpc_strategy`` for this planner (set when it is registered)."""
    Settings: ClassVar[type | None] = None
    """A dataclass of the planner's own config keys, with their types, defaults and docs (its
    section of :class:`~mbrl_lib.configs.ExperimentConfig`), or None where it has none."""

    @classmethod
    def from_config(cls, cfg: Any, **shared: Any) -> Planner:
        """The planner for an experiment config ``cfg``: its own keys read from ``cfg``, the
        shared arguments (``num_sequences``, ``horizon``, the bounds, ``warm_start``,
        ``generator``) passed on as they are."""
        return cls(**shared)

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        """Raise ValueError naming the key where ``cfg``'s values of this planner's keys cannot
        work (before any work is done); nothing to check by default."""
        return None

    @abstractmethod
    def evaluations_per_decision(self, warm: bool = True) -> int:
        """Candidate sequences the objective scores per episode and planning decision (``warm``:
        the decision has a previous one to start from)."""

    def __init__(
        self,
        num_sequences: int,
        horizon: int,
        act_low: Sequence[float] | np.ndarray | Tensor,
        act_high: Sequence[float] | np.ndarray | Tensor,
        *,
        warm_start: bool = False,
        objective: Objective | None = None,
        seed: int | None = None,
        generator: torch.Generator | None = None,
    ) -> None:
        self.num_sequences = check_int("num_sequences", num_sequences, 1)
        self.horizon = check_int("horizon", horizon, 1)
        low = as_bound("act_low", act_low)
        high = as_bound("act_high", act_high)
        if low.shape != high.shape:
            raise ValueError(
                f"act_low and act_high must have the same length, got {low.numel()} and {high.numel()}"
            )
        if (low > high).any():
            raise ValueError(f"act_low must be <= act_high elementwise, got {low.tolist()} and {high.tolist()}")
        self._low64, self._high64 = low, high
        self.act_dim = int(low.numel())
        if not isinstance(warm_start, bool):
            raise TypeError(f"warm_start must be a bool, got {warm_start!r}")
        self.warm_start = warm_start
        if objective is not None and not callable(objective):
            raise TypeError(f"objective must be callable, got {type(objective).__name__}")
        self.objective = objective
        if seed is not None and generator is not None:
            raise ValueError("pass either seed or generator, not both")
        if seed is not None:
            check_int("seed", seed, 0)
        if generator is not None and not isinstance(generator, torch.Generator):
            raise TypeError(f"generator must be a torch.Generator, got {type(generator).__name__}")
        self._seed = seed if seed is not None else int(torch.randint(0, 2**62, (1,)).item())
        self._generator = generator
        self._bounds_cache: dict[tuple[torch.device, torch.dtype], tuple[Tensor, Tensor]] = {}
        # Warm-start memory: the last plan of every episode (P, H, act_dim) and which
        # episodes have one (P,) bool; None until the first plan.
        self._memory: Tensor | None = None
        self._memory_valid: Tensor | None = None
        self._active: Tensor | None = None
        self.last_nonfinite = 0
        """Candidate returns of active episodes that were NaN or infinite in the last
        :meth:`plan` call (each counted once per evaluation); they never win."""
        self.total_nonfinite = 0
        """The same, summed over every call since the planner was built."""

    # ------------------------------------------------------------------ helpers
    @property
    def act_low(self) -> list[float]:
        return self._low64.tolist()

    @property
    def act_high(self) -> list[float]:
        return self._high64.tolist()

    def generator(self, device: torch.device | str) -> torch.Generator:
        """The planner's generator on ``device`` (created from the seed on first use)."""
        device = torch.device(device)
        if self._generator is None:
            self._generator = torch.Generator(device=device)
            self._generator.manual_seed(self._seed)
        gen_dev = self._generator.device
        if gen_dev.type != device.type or (
            device.index is not None and gen_dev.index is not None and gen_dev.index != device.index
        ):
            raise ValueError(
                f"the planner's generator lives on {gen_dev} but start_obs is on {device}; "
                "pass a generator on the planning device"
            )
        return self._generator

    def bounds(self, device: torch.device | str, dtype: torch.dtype) -> tuple[Tensor, Tensor]:
        """(act_low, act_high) as (act_dim,) tensors on device/dtype (cached)."""
        key = (torch.device(device), dtype)
        if key not in self._bounds_cache:
            self._bounds_cache[key] = (
                self._low64.to(device=device, dtype=dtype),
                self._high64.to(device=device, dtype=dtype),
            )
        return self._bounds_cache[key]

    def uniform(self, shape: tuple[int, ...], device: torch.device, dtype: torch.dtype) -> Tensor:
        """Uniform samples in the action box, shape (*shape, act_dim)."""
        low, high = self.bounds(device, dtype)
        out = torch.empty(*shape, self.act_dim, device=device, dtype=dtype)
        out.uniform_(generator=self.generator(device))
        return out.mul_(high - low).add_(low)

    def _check_start_obs(self, start_obs: Tensor) -> None:
        if not isinstance(start_obs, Tensor):
            raise TypeError(
                f"start_obs must be a torch.Tensor of shape (P, obs_dim), got {type(start_obs).__name__}"
            )
        if start_obs.dim() != 2 or start_obs.shape[0] < 1:
            raise ValueError(f"start_obs must have shape (P, obs_dim) with P >= 1, got {tuple(start_obs.shape)}")
        if not start_obs.is_floating_point():
            raise TypeError(f"start_obs must be a floating-point tensor, got dtype {start_obs.dtype}")

    def _resolve_objective(self, objective: Objective | None) -> Objective:
        objective = objective if objective is not None else self.objective
        if objective is None:
            raise ValueError(
                "no objective: pass plan(start_obs, objective) or construct the planner with "
                "objective=..., e.g. ImaginedReturn(model, task)"
            )
        return objective

    def _evaluate(self, objective: Objective, start_obs: Tensor, seqs: Tensor) -> Tensor:
        returns = objective(start_obs, seqs)
        P, K = seqs.shape[:2]
        if not isinstance(returns, Tensor) or tuple(returns.shape) != (P, K):
            got = tuple(returns.shape) if isinstance(returns, Tensor) else type(returns).__name__
            raise ValueError(f"objective must return a (P, K) = ({P}, {K}) tensor, got {got}")
        # A candidate whose imagined trajectory diverged (NaN or infinite return) must never
        # win: argmax and topk would rank NaN above every number. Inactive episodes score -inf
        # by design (see ``plan``'s ``active``) and are not counted.
        bad = ~torch.isfinite(returns)
        if self._active is not None:
            bad &= self._active[:, None]
        n_bad = int(bad.sum())
        if n_bad:
            self.last_nonfinite += n_bad
            self.total_nonfinite += n_bad
            hopeless = bad.all(dim=1)
            if bool(hopeless.any()):
                rows = hopeless.nonzero().squeeze(1).tolist()
                raise NumericalError(
                    f"every one of the {K} candidate returns of episode(s) {rows} is NaN or infinite: "
                    "the model's predictions diverged, so no action can be chosen")
            returns = torch.where(bad, -torch.inf, returns)
        return returns

    # ------------------------------------------------------------------ warm start
    def _shifted_memory(self, P: int, pad: Tensor | None) -> tuple[Tensor, Tensor] | None:
        """Previous plans shifted one step forward, (P, H, act_dim), and their (P,) validity.

        The last step is filled with ``pad`` (act_dim,) or, if None, left as the old last
        action (the caller overwrites it). None if warm start is off or nothing is stored.
        """
        if not self.warm_start or self._memory is None or self._memory_valid is None:
            return None
        if self._memory.shape[0] != P:
            # The number of parallel episodes changed: old plans belong to other episodes.
            self._memory = self._memory_valid = None
            return None
        if not bool(self._memory_valid.any()):
            return None
        shifted = torch.empty_like(self._memory)
        shifted[:, :-1] = self._memory[:, 1:]
        shifted[:, -1] = pad if pad is not None else self._memory[:, -1]
        return shifted, self._memory_valid

    def _remember(self, plan: Tensor) -> None:
        if self.warm_start:
            self._memory = plan.detach().clone()
            self._memory_valid = torch.ones(plan.shape[0], dtype=torch.bool, device=plan.device)

    def reset(self, mask: np.ndarray | Tensor | Sequence[bool] | None = None) -> None:
        """Forget the warm-start plans of the episodes where ``mask`` (P,) is True (all if None)."""
        if mask is None or self._memory_valid is None:
            if mask is None:
                self._memory = self._memory_valid = None
            return
        m = _episode_mask("mask", mask, self._memory_valid.shape[0], self._memory_valid.device)
        with torch.inference_mode():
            self._memory_valid = self._memory_valid & ~m

    # ------------------------------------------------------------------ API
    def plan(
        self,
        start_obs: Tensor,
        objective: Objective | None = None,
        active: Tensor | np.ndarray | Sequence[bool] | None = None,
    ) -> Tensor:
        """Best first action for each of P episodes.

        Args:
            start_obs: (P, obs_dim) current states (floating point; sets device and dtype).
            objective: scores (P, K, H, act_dim) candidates; defaults to ``self.objective``.
            active: optional (P,) bool mask of the episodes whose actions matter. The
                objective is evaluated for those rows only, which saves the model forwards
                of the others; their actions are still returned (within the bounds) but are
                meaningless. Candidates are still *sampled* for every row, so the planner's
                random stream, and hence the actions of the active rows, are the same as
                with ``active=None``. None: every episode is active.

        Returns:
            (P, act_dim) actions within the bounds.

        Example:
            >>> import torch
            >>> from mbrl_lib.planning import RandomShooting
            >>> reward = lambda s, a: -((a[..., 0, :] - 0.5) ** 2).sum(-1)  # (P, K)
            >>> rs = RandomShooting(200, 1, [-1.0], [1.0], seed=0, objective=reward)
            >>> obs = torch.zeros(3, 2)
            >>> full = rs.plan(obs)
            >>> rs = RandomShooting(200, 1, [-1.0], [1.0], seed=0, objective=reward)
            >>> part = rs.plan(obs, active=torch.tensor([True, False, True]))
            >>> bool(torch.equal(full[[0, 2]], part[[0, 2]]))
            True
        """
        self._check_start_obs(start_obs)
        obj = self._resolve_objective(objective)
        self._active, self.last_nonfinite = None, 0
        if active is not None:
            mask = _episode_mask("active", active, start_obs.shape[0], start_obs.device)
            if not bool(mask.all()):
                obj = _masked_objective(obj, mask)
                self._active = mask
        with torch.inference_mode():
            return self._plan(start_obs, obj)

    @abstractmethod
    def _plan(self, start_obs: Tensor, objective: Objective) -> Tensor: ...

    def __repr__(self) -> str:
        return (
            f"{type(self).__name__}(num_sequences={self.num_sequences}, horizon={self.horizon}, "
            f"act_dim={self.act_dim}, warm_start={self.warm_start})"
        )


def _episode_mask(name: str, value: Tensor | np.ndarray | Sequence[bool], P: int, device: torch.device) -> Tensor:
    """Check and convert a per-episode mask argument ``name`` to a (P,) bool tensor on ``device``."""
    if isinstance(value, Tensor):
        mask = value.to(device)
    else:
        mask = torch.as_tensor(np.asarray(value), device=device)
    if mask.dtype != torch.bool:
        raise TypeError(f"{name} must be a boolean mask, got dtype {mask.dtype}")
    if tuple(mask.shape) != (P,):
        raise ValueError(f"{name} must have shape ({P},) (one flag per episode), got {tuple(mask.shape)}")
    return mask


def _masked_objective(objective: Objective, mask: Tensor) -> Objective:
    """The objective evaluated on the rows where ``mask`` (P,) is True; -inf elsewhere.

    An inactive row's candidates all score -inf, so the planners still return an action
    for it (random shooting its first candidate, CEM an arbitrary refit) without ever
    imagining it.
    """
    rows = mask.nonzero().squeeze(1)

    def masked(start_obs: Tensor, seqs: Tensor) -> Tensor:
        P, K = seqs.shape[:2]
        n = int(rows.numel())
        if n == 0:
            return seqs.new_full((P, K), -torch.inf)
        sub = objective(start_obs[rows], seqs[rows])
        # checked here, not only by the caller: a (K,) result would broadcast into every row
        if not isinstance(sub, Tensor) or tuple(sub.shape) != (n, K):
            got = tuple(sub.shape) if isinstance(sub, Tensor) else type(sub).__name__
            raise ValueError(f"objective must return a (P, K) = ({n}, {K}) tensor, got {got}")
        out = sub.new_full((P, K), -torch.inf)
        out[rows] = sub
        return out

    return masked
