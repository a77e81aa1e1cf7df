"""MPPI: model-predictive path integral control (Williams et al., 2017, "Information Theoretic MPC
for Model-Based Reinforcement Learning").

Instead of keeping a few elites, MPPI averages *all* samples, each weighted by the exponential
of its return. With a nominal plan ``U`` (H x act_dim), K perturbed sequences
``V_k = clip(U + sigma * n_k)`` and their returns ``R_k``:

    w_k = exp((R_k - max_j R_j) / lambda) / sum_j exp((R_j - max_j R_j) / lambda)     (1)
    U  <- sum_k w_k V_k                                                                (2)

This is the reward-weighted form of the update: the paper's weights also carry a control-cost
term (``lambda * u^T Sigma^-1 eps`` for a perturbation ``eps`` of the nominal controls ``u``), left
out here, and ``U`` is replaced by the weighted average, not smoothed after it.
The temperature ``lambda`` sets how greedy the update is: as ``lambda -> 0`` it picks the best
sample (random shooting around ``U``), as ``lambda -> inf`` it averages all samples equally.
Subtracting ``max_j R_j`` changes nothing mathematically and keeps ``exp`` from overflowing.
The noise ``n_k`` is colored along time (``noise_beta``; 0 is the white noise of the paper, larger
values smooth the perturbations). With ``warm_start`` the next decision starts from ``U`` shifted
one step, its last action the box's middle; the first action of ``U`` is executed.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from mbrl_lib.planning.base import Objective, Planner
from mbrl_lib.planning.checks import check_float, check_int, per_action_std, uniform_std
from mbrl_lib.planning.noise import colored_noise
from mbrl_lib.planning.registry import register_planner

__all__ = ["MPPI", "MPPISettings"]


@dataclass
class MPPISettings:
    """MPPI's keys in an experiment config."""

    mppi_temperature: float = 1.0
    """MPPI: temperature lambda of the exponential weights, in units of imagined return (> 0)."""
    mppi_noise_std: float | None = None
    """MPPI: std of the perturbations (null: (high - low) / sqrt(12), the uniform std)."""
    mppi_noise_beta: float = 0.0
    """MPPI: exponent of the colored noise of the perturbations (0 white, as the paper)."""
    mppi_num_iters: int = 1
    """MPPI: updates of the plan per decision (warm start carries it between decisions)."""

    @staticmethod
    def check(cfg: Any) -> None:
        """The values of these keys that no MPPI can use, named (ValueError)."""
        if cfg.mppi_num_iters < 1:
            raise ValueError(f"mppi_num_iters must be >= 1, got {cfg.mppi_num_iters}")
        if cfg.mppi_noise_beta < 0:
            raise ValueError(f"mppi_noise_beta must be >= 0, got {cfg.mppi_noise_beta}")
        if cfg.mppi_temperature <= 0:
            raise ValueError(f"mppi_temperature must be > 0, got {cfg.mppi_temperature}")
        if cfg.mppi_noise_std is not None and cfg.mppi_noise_std <= 0:
            raise ValueError(f"mppi_noise_std must be > 0 or null, got {cfg.mppi_noise_std}")


@register_planner("mppi")
class MPPI(Planner):
    """Exponentially weighted averaging of perturbed plans (eqs. (1)-(2) of the module docstring).

    Args:
        num_sequences, horizon, act_low, act_high: K (perturbed sequences per iteration), H
            and the (act_dim,) action bounds, positional.
        temperature: lambda > 0, in units of return (the planner's objective).
        noise_std: sigma, a float or (act_dim,) values (default: the std of the uniform
            distribution on the box, ``(high - low) / sqrt(12)``).
        noise_beta: exponent of the colored noise along time (0: white).
        num_iters: updates of U per decision (MPPI usually does 1 and relies on warm start).
        warm_start: start each decision from the previous U shifted one step.
        objective, seed, generator: see :class:`~mbrl_lib.planning.base.Planner`.

    After :meth:`plan`: ``last_plan`` (P, H, act_dim) the updated U, ``last_weights`` (P, K)
    the weights of the last update, ``last_returns`` (P, K) the returns of its samples.

    Example:
        >>> import torch
        >>> from mbrl_lib.planning import MPPI
        >>> target = torch.tensor([0.3, -0.6])
        >>> score = lambda s, a: -((a - target) ** 2).sum(-1).sum(-1)  # (P, K)
        >>> mppi = MPPI(256, 5, [-1, -1], [1, 1], temperature=0.2, num_iters=4, seed=0,
        ...             objective=score)
        >>> action = mppi.plan(torch.zeros(1, 2))
        >>> bool(((action - target).abs() < 0.2).all())
        True
    """

    Settings = MPPISettings

    @classmethod
    def from_config(cls, cfg: Any, **shared: Any) -> MPPI:
        return cls(temperature=cfg.mppi_temperature, noise_std=cfg.mppi_noise_std,
                   noise_beta=cfg.mppi_noise_beta, num_iters=cfg.mppi_num_iters, **shared)

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        MPPISettings.check(cfg)

    def __init__(self, *args: Any, temperature: float = 1.0, noise_std: float | Sequence[float] | None = None,
                 noise_beta: float = 0.0, num_iters: int = 1, **shared: Any) -> None:
        shared.setdefault("warm_start", True)     # MPPI refines one plan from decision to decision
        super().__init__(*args, **shared)
        self.temperature = check_float("temperature", temperature, 0.0, low_open=True)
        self.num_iters = check_int("num_iters", num_iters, 1)
        self.noise_beta = check_float("noise_beta", noise_beta, 0.0)
        self._noise_std64 = (uniform_std(self._low64, self._high64) if noise_std is None
                             else per_action_std("noise_std", noise_std, self.act_dim, positive=True))
        self.last_plan: Tensor | None = None
        self.last_weights: Tensor | None = None
        self.last_returns: Tensor | None = None

    def __repr__(self) -> str:
        return (
            f"MPPI(num_sequences={self.num_sequences}, horizon={self.horizon}, "
            f"temperature={self.temperature}, noise_beta={self.noise_beta}, "
            f"num_iters={self.num_iters}, act_dim={self.act_dim}, warm_start={self.warm_start})"
        )

    def evaluations_per_decision(self, warm: bool = True) -> int:
        """Candidate sequences scored per episode and decision: ``K * num_iters``."""
        return self.num_sequences * self.num_iters

    def _plan(self, start_obs: Tensor, objective: Objective) -> Tensor:
        P = start_obs.shape[0]
        K, H, A = self.num_sequences, self.horizon, self.act_dim
        device, dtype = start_obs.device, start_obs.dtype
        low, high = self.bounds(device, dtype)
        mid = (low + high) / 2
        plan = mid.expand(P, H, A).clone()
        warm = self._shifted_memory(P, pad=mid)
        if warm is not None:
            shifted, valid = warm
            plan = torch.where(valid.view(P, 1, 1), shifted, plan)
        sigma = self._noise_std64.to(device=device, dtype=dtype)
        gen = self.generator(device)
        weights = returns = None
        for _ in range(self.num_iters):
            noise = colored_noise(
                (P, K, A), H, self.noise_beta, generator=gen, device=device, dtype=dtype
            ).transpose(-1, -2)  # (P, K, H, A)
            seqs = torch.clamp(plan.unsqueeze(1) + sigma * noise, low, high)
            returns = self._evaluate(objective, start_obs, seqs).float()  # (P, K)
            best = returns.max(dim=1, keepdim=True).values
            # Rows whose every return is -inf (inactive episodes) get uniform weights.
            shifted_ret = torch.where(torch.isfinite(best), returns - best, torch.zeros_like(returns))
            weights = torch.softmax(shifted_ret / self.temperature, dim=1)  # eq. (1)
            plan = torch.einsum("pk,pkha->pha", weights.to(dtype), seqs)  # eq. (2)
        self._remember(plan)
        self.last_plan, self.last_weights, self.last_returns = plan, weights, returns
        return plan[:, 0].clone()
