"""What an optimizer saw, for figures: every batch it scored, and CEM's refits rebuilt from them.

CEM calls its objective once per iteration with all its candidates, so wrapping the objective in
a :class:`ScoreRecorder` keeps, per iteration, the candidates and their scores; :func:`cem_refits`
then selects the elites of each iteration again and refits the Gaussian to them (step 3 of CEM
with ``alpha = 1``), which is what the book draws. The example checks that the last refit is the
planner's own final distribution.

>>> import torch
>>> from mbrl_lib.planning import CEM
>>> from mbrl_lib.planning.trace import ScoreRecorder, cem_refits
>>> recorder = ScoreRecorder(lambda start_obs, actions: -(actions ** 2).sum((-1, -2)))
>>> cem = CEM(50, 1, [-1.0, -1.0], [1.0, 1.0], num_iters=3, num_elites=5, alpha=1.0, seed=0)
>>> _ = cem.plan(torch.zeros(1, 1), recorder)
>>> refits = cem_refits(recorder.calls, num_elites=5)
>>> len(refits), tuple(refits[0]["samples"].shape)
(3, (50, 1, 2))
>>> torch.allclose(refits[-1]["mean"], cem.last_mean[0])
True
"""

from __future__ import annotations

from collections.abc import Callable

import torch
from torch import Tensor


class ScoreRecorder:
    """An objective ``(start_obs, actions (P, K, H, d)) -> scores (P, K)`` that keeps every batch.

    ``calls[m]`` is ``(actions, scores)`` of the objective's m-th call (for CEM: iteration m).
    """

    def __init__(self, objective: Callable[[Tensor, Tensor], Tensor]) -> None:
        self.objective = objective
        self.calls: list[tuple[Tensor, Tensor]] = []

    def __call__(self, start_obs: Tensor, actions: Tensor) -> Tensor:
        scores = self.objective(start_obs, actions)
        self.calls.append((actions.clone(), scores.clone()))
        return scores


def cem_refits(calls: list[tuple[Tensor, Tensor]], num_elites: int, problem: int = 0) -> list[dict[str, Tensor]]:
    """Per recorded iteration of one planning problem: its candidates and the Gaussian refit to its elites.

    Returns one dict per iteration: ``samples`` (K, H, d), ``scores`` (K,), ``elite`` (K,) bool mask,
    and ``mean``, ``std`` (H, d), the maximum-likelihood diagonal Gaussian of the ``num_elites``
    best candidates (``alpha = 1``: no smoothing with the previous distribution).
    """
    out = []
    for actions, scores in calls:
        index = scores[problem].topk(num_elites).indices
        elites = actions[problem, index]
        mask = torch.zeros(actions.shape[1], dtype=torch.bool)
        mask[index] = True
        out.append(dict(samples=actions[problem], scores=scores[problem], elite=mask,
                        mean=elites.mean(0), std=elites.std(0, correction=0)))
    return out
