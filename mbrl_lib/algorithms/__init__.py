"""The algorithms, one file each, readable top to bottom, and chosen by name from a config.

``mpc`` (:mod:`~mbrl_lib.algorithms.mpc`): model-based control with on-policy data aggregation,
Algorithm 1 of both assignments. ``mbpo`` (:mod:`~mbrl_lib.algorithms.mbpo`): SAC trained on
real and model data, the second assignment's Problem 6 (rollout length 0 is SAC alone). Both
refit the dynamics model the same way (:mod:`~mbrl_lib.algorithms.model_fit`).

>>> sorted(ALGORITHMS)
['mbpo', 'mbpo_paper', 'mpc']
"""

from __future__ import annotations

from typing import TYPE_CHECKING

from mbrl_lib.algorithms.base import Algorithm
from mbrl_lib.algorithms.mbpo import MBPO
from mbrl_lib.algorithms.mbpo_paper import MBPOPaper
from mbrl_lib.algorithms.mpc import MPCWithAggregation

if TYPE_CHECKING:
    import torch

    from mbrl_lib.configs import ExperimentConfig

ALGORITHMS: dict[str, type[Algorithm]] = {"mpc": MPCWithAggregation, "mbpo": MBPO, "mbpo_paper": MBPOPaper}
"""A config's ``algorithm`` -> the class that runs it."""


def build_algorithm(cfg: ExperimentConfig, device: torch.device) -> Algorithm:
    """The algorithm ``cfg.algorithm`` names, built for ``cfg`` on ``device``."""
    try:
        return ALGORITHMS[cfg.algorithm](cfg, device)
    except KeyError:
        raise ValueError(f"algorithm {cfg.algorithm!r} is not one of {sorted(ALGORITHMS)}") from None


__all__ = ["ALGORITHMS", "Algorithm", "build_algorithm"]
