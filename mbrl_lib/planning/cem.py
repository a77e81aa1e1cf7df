"""Cross-entropy method planner (section 3.2 of the 2023 assignment; PETS, Chua et al. 2018)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import torch
from torch import Tensor

from mbrl_lib.planning.base import Objective, Planner
from mbrl_lib.planning.checks import (
    check_elites,
    check_float,
    check_int,
    per_action_std,
    uniform_std,
)
from mbrl_lib.planning.registry import register_planner

__all__ = ["CEM", "CEMSettings"]


@dataclass
class CEMSettings:
    """CEM's keys in an experiment config (iCEM reads the first two as well)."""

    cem_num_iters: int = 4
    """CEM iterations M (refits of the sampling distribution)."""
    cem_num_elites: int = 5
    """CEM elites J: the best sequences the Gaussian is refit on."""
    cem_alpha: float = 1.0
    """CEM smoothing: new mean = alpha * elite mean + (1 - alpha) * old mean (same for std)."""

    @staticmethod
    def check(cfg: Any) -> None:
        """The values of these keys that no CEM can use, named (ValueError)."""
        for key in ("cem_num_iters", "cem_num_elites"):
            if getattr(cfg, key) < 1:
                raise ValueError(f"{key} must be >= 1, got {getattr(cfg, key)}")
        if cfg.cem_num_elites > cfg.mpc_num_action_sequences:
            raise ValueError(f"cem_num_elites ({cfg.cem_num_elites}) must not exceed mpc_num_action_sequences "
                             f"({cfg.mpc_num_action_sequences})")
        if not 0.0 <= cfg.cem_alpha <= 1.0:
            raise ValueError(f"cem_alpha must be in [0, 1], got {cfg.cem_alpha}")


@register_planner("cem")
class CEM(Planner):
    """Iteratively refit a diagonal Gaussian over action sequences to the elite candidates.

    Per episode, with ``mean_0 = (low + high) / 2`` and ``std_0 = (high - low) / sqrt(12)``
    (the moments of the uniform distribution on the box):

    1. iteration 0 samples K sequences uniformly in the box; iteration i > 0 samples
       them from N(mean, diag(std^2)), clipped to the bounds;
    2. the J candidates with the highest objective are the elites;
    3. ``mean <- alpha * elite_mean + (1 - alpha) * mean`` and
       ``std <- alpha * elite_std + (1 - alpha) * std`` (elite_std: population std, ddof 0);

    repeated M = num_iters times; the first action of the final mean is returned.
    Smoothing is applied at every refit including the first, against (mean_0, std_0), so
    ``alpha=0`` leaves the distribution unchanged and ``alpha=1`` is the plain refit. (The
    2023 starter code instead takes the first refit unsmoothed; with its default alpha=1
    the two agree.)

    Args:
        num_sequences, horizon, act_low, act_high: K (samples per iteration), H and the
            (act_dim,) action bounds, positional, as for every :class:`~mbrl_lib.planning.base.Planner`.
        num_iters: M >= 1 (keyword).
        num_elites: J, 1 <= J <= K (keyword).
        alpha: smoothing weight in [0, 1] of the new elite statistics.
        warm_start: if True, an episode's initial mean is its previous final mean shifted
            one step forward, with the mid-action appended; its initial std is reset to
            ``init_std`` and iteration 0 samples from that Gaussian (clipped) instead of
            uniformly. Episodes without a stored plan start uniformly as above.
        init_std: std used around a warm-started mean: a float or (act_dim,) values
            (default: the uniform std ``std_0``).
        objective, seed, generator: see :class:`~mbrl_lib.planning.base.Planner`.

    After :meth:`plan`: ``last_mean``/``last_std`` (P, H, act_dim) final distribution,
    ``last_returns`` (P, K) returns of the last iteration's samples, ``last_elite_returns``
    (P, J) their elite returns.
    """

    Settings = CEMSettings

    @classmethod
    def from_config(cls, cfg: Any, **shared: Any) -> CEM:
        return cls(num_iters=cfg.cem_num_iters, num_elites=cfg.cem_num_elites, alpha=cfg.cem_alpha, **shared)

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        CEMSettings.check(cfg)

    def __init__(self, *args: Any, num_iters: int, num_elites: int, alpha: float = 1.0,
                 init_std: float | Sequence[float] | None = None, **shared: Any) -> None:
        super().__init__(*args, **shared)
        self.num_iters = check_int("num_iters", num_iters, 1)
        self.num_elites = check_elites(num_elites, self.num_sequences)
        self.alpha = check_float("alpha", alpha, 0.0, 1.0)
        self._init_std64 = (uniform_std(self._low64, self._high64) if init_std is None
                            else per_action_std("init_std", init_std, self.act_dim))
        self.last_mean: Tensor | None = None
        self.last_std: Tensor | None = None
        self.last_returns: Tensor | None = None
        self.last_elite_returns: Tensor | None = None

    def __repr__(self) -> str:
        return (
            f"CEM(num_sequences={self.num_sequences}, horizon={self.horizon}, "
            f"num_iters={self.num_iters}, num_elites={self.num_elites}, alpha={self.alpha}, "
            f"act_dim={self.act_dim}, warm_start={self.warm_start})"
        )

    def evaluations_per_decision(self, warm: bool = True) -> int:
        """Candidate sequences scored per episode and decision: ``K * num_iters``."""
        return self.num_sequences * self.num_iters

    def _plan(self, start_obs: Tensor, objective: Objective) -> Tensor:
        P = start_obs.shape[0]
        K, H, J, A = self.num_sequences, self.horizon, self.num_elites, self.act_dim
        device, dtype = start_obs.device, start_obs.dtype
        gen = self.generator(device)
        low, high = self.bounds(device, dtype)
        mid = (low + high) / 2
        mean = mid.expand(P, H, A).clone()
        std = uniform_std(low, high).expand(P, H, A).clone()
        warm = self._shifted_memory(P, pad=mid)
        valid = None
        if warm is not None:
            shifted, valid = warm
            v = valid.view(P, 1, 1)
            mean = torch.where(v, shifted, mean)
            std = torch.where(v, self._init_std64.to(device=device, dtype=dtype), std)

        noise = torch.empty(P, K, H, A, device=device, dtype=dtype)
        arange_p = torch.arange(P, device=device).view(P, 1)
        for i in range(self.num_iters):
            if i == 0:
                seqs = self.uniform((P, K, H), device, dtype)
                if valid is not None:
                    # Warm-started episodes sample around their shifted plan instead.
                    noise.normal_(generator=gen)
                    gauss = torch.addcmul(mean.unsqueeze(1), std.unsqueeze(1), noise)
                    gauss = torch.clamp(gauss, low, high)
                    seqs = torch.where(valid.view(P, 1, 1, 1), gauss, seqs)
            else:
                noise.normal_(generator=gen)
                seqs = torch.addcmul(mean.unsqueeze(1), std.unsqueeze(1), noise)
                seqs = torch.clamp(seqs, low, high)
            returns = self._evaluate(objective, start_obs, seqs)  # (P, K)
            elite_ret, elite_idx = returns.topk(J, dim=1)  # (P, J), top-J by return
            elites = seqs[arange_p, elite_idx]  # (P, J, H, A)
            elite_mean = elites.mean(dim=1)
            elite_std = elites.std(dim=1, correction=0) if J > 1 else torch.zeros_like(elite_mean)
            # Smoothed refit (section 3.2): theta <- alpha * theta_elite + (1 - alpha) * theta.
            mean = torch.lerp(mean, elite_mean, self.alpha)
            std = torch.lerp(std, elite_std, self.alpha)
        self._remember(mean)
        self.last_mean, self.last_std = mean, std
        self.last_returns, self.last_elite_returns = returns, elite_ret
        return mean[:, 0].clone()
