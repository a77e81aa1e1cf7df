"""iCEM: the improved cross-entropy method of Pinneri et al. (2020), "Sample-efficient
Cross-Entropy Method for Real-time Planning".

It keeps CEM's loop (sample, keep the elites, refit a diagonal Gaussian) and changes five
things, each aimed at fewer samples for the same plan quality:

1. **Colored noise.** Samples are ``mean + std * n`` with ``n`` power-law noise along time
   (:func:`~mbrl_lib.planning.noise.colored_noise`, exponent ``noise_beta``): correlated pushes
   instead of white jitter.
2. **A shrinking population.** Iteration ``i`` draws ``N_i = max(round(N * decay**-i), 2 J)``
   new samples: many while the distribution is broad, few once it has narrowed.
3. **Elites kept across iterations.** A fraction ``keep_elites`` of the previous iteration's
   elites is scored again with the new samples, so a good sequence is not lost to sampling.
4. **Elites kept across time steps.** With ``warm_start``, the first iteration of the next
   decision also gets that fraction of the last elites, shifted one step (their missing last
   action is the box's middle), and the mean is the previous mean shifted the same way.
5. **The best action seen.** The plan executed is the best sequence scored in any iteration,
   not the final mean (which no sample may be close to); the last iteration also scores the
   mean itself.

The refit is CEM's (eqs. in :class:`~mbrl_lib.planning.cem.CEM`), smoothed with ``alpha`` as
the weight of the new elite statistics: ``mean <- alpha * elite_mean + (1 - alpha) * mean``.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch
from torch import Tensor

from mbrl_lib.planning.base import Objective, Planner
from mbrl_lib.planning.cem import CEMSettings
from mbrl_lib.planning.checks import (
    check_elites,
    check_float,
    check_int,
    per_action_std,
    uniform_std,
)
from mbrl_lib.planning.noise import colored_noise
from mbrl_lib.planning.registry import register_planner

__all__ = ["ICEM", "ICEMSettings"]


@dataclass
class ICEMSettings(CEMSettings):
    """iCEM's keys in an experiment config: CEM's iteration and elite counts, and its own."""

    icem_noise_beta: float = 2.0
    """iCEM: exponent of the colored noise along time (0 white; larger: smoother sequences)."""
    icem_population_decay: float = 1.25
    """iCEM: the population shrinks by this factor per iteration (>= 1)."""
    icem_keep_elites: float = 0.3
    """iCEM: fraction of the elites carried to the next iteration and (shifted) to the next step."""
    icem_alpha: float = 0.9
    """iCEM: weight of the new elite statistics in each refit (the paper's momentum 0.1)."""

    @staticmethod
    def check(cfg: Any) -> None:
        """The values of these keys that no iCEM can use, named (ValueError)."""
        CEMSettings.check(cfg)
        if cfg.icem_noise_beta < 0:
            raise ValueError(f"icem_noise_beta must be >= 0, got {cfg.icem_noise_beta}")
        if cfg.icem_population_decay < 1:
            raise ValueError(f"icem_population_decay must be >= 1, got {cfg.icem_population_decay}")
        for key in ("icem_keep_elites", "icem_alpha"):
            if not 0.0 <= getattr(cfg, key) <= 1.0:
                raise ValueError(f"{key} must be in [0, 1], got {getattr(cfg, key)}")


@register_planner("icem")
class ICEM(Planner):
    """The improved cross-entropy method (see the module docstring for the five changes).

    Args:
        num_sequences, horizon, act_low, act_high: N (new samples of the first iteration;
            later ones shrink by ``decay``), H and the (act_dim,) action bounds, positional.
        num_iters: M >= 1 refits per decision (keyword).
        num_elites: J, the best sequences the Gaussian is refit on, 1 <= J <= N (keyword).
        alpha: weight in [0, 1] of the new elite statistics in the refit (the paper's
            momentum 0.1 on the old mean is ``alpha = 0.9``).
        noise_beta: exponent of the colored noise (0: white, as CEM; larger: smoother sequences).
        population_decay: ``decay >= 1`` of the population per iteration (the paper: 1.25).
        keep_elites: fraction in [0, 1] of the elites carried to the next iteration and, with
            ``warm_start``, to the next decision (the paper: 0.3).
        warm_start: start each decision from the previous mean and elites shifted one step.
        init_std: std of a warm-started decision's first iteration: a float or (act_dim,)
            values (default: the std of the uniform distribution on the box).
        objective, seed, generator: see :class:`~mbrl_lib.planning.base.Planner`.

    After :meth:`plan`: ``last_mean``/``last_std`` (P, H, act_dim) final distribution,
    ``last_best_returns`` (P,) the return of the executed plan, ``last_plan`` (P, H, act_dim),
    and ``last_evaluations``: candidate sequences scored per episode in that call.

    Example:
        >>> import torch
        >>> from mbrl_lib.planning import ICEM
        >>> target = torch.tensor([0.3, -0.6])
        >>> score = lambda s, a: -((a - target) ** 2).sum(-1).sum(-1)  # (P, K)
        >>> icem = ICEM(64, 5, num_iters=3, num_elites=8, act_low=[-1, -1], act_high=[1, 1],
        ...             seed=0, objective=score)
        >>> action = icem.plan(torch.zeros(1, 2))
        >>> bool(((action - target).abs() < 0.25).all())
        True
    """

    Settings = ICEMSettings

    @classmethod
    def from_config(cls, cfg: Any, **shared: Any) -> ICEM:
        return cls(num_iters=cfg.cem_num_iters, num_elites=cfg.cem_num_elites, alpha=cfg.icem_alpha,
                   noise_beta=cfg.icem_noise_beta, population_decay=cfg.icem_population_decay,
                   keep_elites=cfg.icem_keep_elites, **shared)

    @classmethod
    def check_config(cls, cfg: Any) -> None:
        ICEMSettings.check(cfg)

    def __init__(self, *args: Any, num_iters: int, num_elites: int, alpha: float = 0.9, noise_beta: float = 2.0,
                 population_decay: float = 1.25, keep_elites: float = 0.3,
                 init_std: float | Sequence[float] | None = None, **shared: Any) -> None:
        shared.setdefault("warm_start", True)     # iCEM keeps elites across decisions by design
        super().__init__(*args, **shared)
        self.num_iters = check_int("num_iters", num_iters, 1)
        self.num_elites = check_elites(num_elites, self.num_sequences)
        self.alpha = check_float("alpha", alpha, 0.0, 1.0)
        self.noise_beta = check_float("noise_beta", noise_beta, 0.0)
        self.population_decay = check_float("population_decay", population_decay, 1.0)
        self.keep_elites = check_float("keep_elites", keep_elites, 0.0, 1.0)
        self._init_std64 = (uniform_std(self._low64, self._high64) if init_std is None
                            else per_action_std("init_std", init_std, self.act_dim))
        self._elite_memory: Tensor | None = None  # (P, n_keep, H, A) last decision's elites
        self.last_mean: Tensor | None = None
        self.last_std: Tensor | None = None
        self.last_plan: Tensor | None = None
        self.last_best_returns: Tensor | None = None
        self.last_evaluations = 0

    def __repr__(self) -> str:
        return (
            f"ICEM(num_sequences={self.num_sequences}, horizon={self.horizon}, "
            f"num_iters={self.num_iters}, num_elites={self.num_elites}, alpha={self.alpha}, "
            f"noise_beta={self.noise_beta}, population_decay={self.population_decay}, "
            f"keep_elites={self.keep_elites}, act_dim={self.act_dim}, warm_start={self.warm_start})"
        )

    # ------------------------------------------------------------------ budget
    def population(self, iteration: int) -> int:
        """New samples drawn at ``iteration``: ``max(round(N * decay**-i), 2 J)``, at most N."""
        shrunk = int(round(self.num_sequences * self.population_decay ** (-iteration)))
        return min(self.num_sequences, max(shrunk, 2 * self.num_elites))

    @property
    def num_kept(self) -> int:
        """Elites carried to the next iteration (and decision): ``round(keep_elites * J)``."""
        return int(round(self.keep_elites * self.num_elites))

    def evaluations_per_decision(self, warm: bool = True) -> int:
        """Candidate sequences scored per episode and decision (the model evaluations / H / E).

        ``warm``: whether the decision has a previous one to keep elites from.
        """
        total = sum(self.population(i) for i in range(self.num_iters))
        total += self.num_kept * (self.num_iters - 1)
        if warm and self.warm_start:
            total += self.num_kept
        return total + 1  # the mean, scored at the last iteration

    def reset(self, mask: np.ndarray | Tensor | Sequence[bool] | None = None) -> None:
        super().reset(mask)
        if mask is None:
            self._elite_memory = None

    # ------------------------------------------------------------------ plan
    def _sample(self, mean: Tensor, std: Tensor, n: int, low: Tensor, high: Tensor) -> Tensor:
        """``n`` sequences per episode: ``clip(mean + std * colored noise)``, (P, n, H, A)."""
        P, H, A = mean.shape
        noise = colored_noise(
            (P, n, A), H, self.noise_beta, generator=self.generator(mean.device),
            device=mean.device, dtype=mean.dtype,
        ).transpose(-1, -2)  # (P, n, H, A): correlated along H
        return torch.clamp(torch.addcmul(mean.unsqueeze(1), std.unsqueeze(1), noise), low, high)

    def _plan(self, start_obs: Tensor, objective: Objective) -> Tensor:
        P = start_obs.shape[0]
        H, J, A = self.horizon, self.num_elites, self.act_dim
        device, dtype = start_obs.device, start_obs.dtype
        low, high = self.bounds(device, dtype)
        mid = (low + high) / 2
        mean = mid.expand(P, H, A).clone()
        std = uniform_std(low, high).expand(P, H, A).clone()
        kept: Tensor | None = None  # (P, n_keep, H, A) elites carried into this iteration
        warm = self._shifted_memory(P, pad=mid)
        if warm is not None:
            shifted, valid = warm
            v = valid.view(P, 1, 1)
            mean = torch.where(v, shifted, mean)
            std = torch.where(v, self._init_std64.to(device=device, dtype=dtype), std)
            if self._elite_memory is not None and self.num_kept > 0:
                # 4. last decision's elites, shifted; episodes without a plan get fresh
                # uniform sequences in their place (scored like any other sample).
                old = self._elite_memory
                moved = torch.empty_like(old)
                moved[:, :, :-1] = old[:, :, 1:]
                moved[:, :, -1] = mid
                fresh = self.uniform(tuple(old.shape[:2]) + (H,), device, dtype)
                kept = torch.where(valid.view(P, 1, 1, 1), moved, fresh)

        arange_p = torch.arange(P, device=device).view(P, 1)
        best_plan = mean.clone()
        best_ret = torch.full((P,), -torch.inf, device=device, dtype=torch.float32)
        evaluations = 0
        elites = None
        for i in range(self.num_iters):
            samples = self._sample(mean, std, self.population(i), low, high)
            parts = [samples]
            if kept is not None:
                parts.append(kept)  # 3. (and 4. at i = 0)
            if i == self.num_iters - 1:
                parts.append(mean.unsqueeze(1))  # 5. the mean itself is a candidate
            seqs = torch.cat(parts, dim=1) if len(parts) > 1 else samples
            evaluations += seqs.shape[1]
            returns = self._evaluate(objective, start_obs, seqs)  # (P, n_i)
            elite_ret, elite_idx = returns.topk(J, dim=1)
            elites = seqs[arange_p, elite_idx]  # (P, J, H, A), best first
            # 5. remember the best sequence seen in any iteration
            better = elite_ret[:, 0].float() > best_ret
            best_plan = torch.where(better.view(P, 1, 1), elites[:, 0], best_plan)
            best_ret = torch.where(better, elite_ret[:, 0].float(), best_ret)
            elite_mean = elites.mean(dim=1)
            elite_std = elites.std(dim=1, correction=0) if J > 1 else torch.zeros_like(elite_mean)
            mean = torch.lerp(mean, elite_mean, self.alpha)
            std = torch.lerp(std, elite_std, self.alpha)
            kept = elites[:, : self.num_kept] if self.num_kept > 0 else None

        if self.warm_start:
            self._remember(mean)
            self._elite_memory = None if kept is None else kept.clone()
        self.last_mean, self.last_std = mean, std
        self.last_plan, self.last_best_returns = best_plan, best_ret
        self.last_evaluations = evaluations
        return best_plan[:, 0].clone()
