"""Random-shooting MPC (Algorithm 2 of the 2017 assignment; eq. 8 of the 2023 one)."""

from __future__ import annotations

from typing import Any

import torch
from torch import Tensor

from mbrl_lib.planning.base import Objective, Planner
from mbrl_lib.planning.registry import register_planner

__all__ = ["RandomShooting"]


@register_planner("random")
class RandomShooting(Planner):
    """Sample K uniform action sequences, return the first action of the best one.

    For each of P episodes: draw K sequences of H actions uniformly in the action box,
    score them with the objective (imagined return), and return ``a_0`` of
    ``argmax_k return_k`` (eq. 8: the best of K random sequences).

    Args:
        num_sequences: K.
        horizon: H.
        act_low, act_high: (act_dim,) action bounds.
        warm_start: if True, candidate 0 of each episode is its previous best sequence
            shifted one step forward, its last step a fresh uniform sample; the other
            K - 1 candidates stay uniform. Ties go to the warm-started candidate.
        objective, seed, generator: see :class:`~mbrl_lib.planning.base.Planner`.

    After :meth:`plan`, ``last_returns`` (P, K) and ``last_plan`` (P, H, act_dim, the
    chosen sequences) hold the last call's results.
    """

    def __init__(self, *args: Any, **shared: Any) -> None:
        super().__init__(*args, **shared)
        self.last_returns: Tensor | None = None
        self.last_plan: Tensor | None = None

    def evaluations_per_decision(self, warm: bool = True) -> int:
        """Candidate sequences scored per episode and decision: ``K``."""
        return self.num_sequences

    def _plan(self, start_obs: Tensor, objective: Objective) -> Tensor:
        P = start_obs.shape[0]
        K, H = self.num_sequences, self.horizon
        device, dtype = start_obs.device, start_obs.dtype
        seqs = self.uniform((P, K, H), device, dtype)  # (P, K, H, A)
        warm = self._shifted_memory(P, pad=None)
        if warm is not None:
            shifted, valid = warm
            # Candidate 0 <- previous best shifted by one; its last step stays uniform.
            v = valid.view(P, 1, 1)
            seqs[:, 0, :-1] = torch.where(v, shifted[:, :-1], seqs[:, 0, :-1])
        returns = self._evaluate(objective, start_obs, seqs)
        best = returns.argmax(dim=1)  # (P,)  first maximum: ties favour candidate 0
        plan = seqs[torch.arange(P, device=device), best]  # (P, H, A)
        self._remember(plan)
        self.last_returns = returns
        self.last_plan = plan
        return plan[:, 0].clone()
