"""What the library knows of one task, in one place: :class:`EnvSpec`.

Each environment module ends with its spec (``obstacles.py``, ``reacher7dof.py``,
``half_cheetah.py``, ``half_cheetah_2017.py``; gymnasium's own tasks in
``gymnasium_tasks.py``), and every table the library keeps of its tasks is read off the specs:
the gymnasium registrations (:mod:`mbrl_lib.envs`), the batched task functions
(:func:`mbrl_lib.envs.get_task`), the task revisions runs record, and the code files the
report falls back on where no fingerprint can be compared.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import torch
from torch import Tensor

RewardFn = Callable[[Tensor, Tensor, Tensor], Tensor]
"""``reward(obs (*B, obs_dim), act (*B, act_dim), next_obs (*B, obs_dim)) -> (*B,)``."""
TerminatedFn = Callable[[Tensor, Tensor, Tensor], Tensor]
"""Same signature as :data:`RewardFn`, a bool tensor ``(*B,)``."""


def never_terminated(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Never terminated: a bool tensor of False, shape ``(*B,)``."""
    return torch.zeros(next_obs.shape[:-1], dtype=torch.bool, device=next_obs.device)


def ctrl_cost(act: Tensor, weight: float) -> Tensor:
    """``weight * ||a||^2`` over the last axis."""
    return weight * act.square().sum(-1)


@dataclass(frozen=True)
class EnvSpec:
    """One task: its gymnasium id and registration, its batched reward and termination for
    planning (written once in torch, checked against ``env.step`` in the tests), and what the
    record of a run needs (its revision and code)."""

    env_id: str
    reward: RewardFn
    """The batched reward; its docstring says what is exact and what is approximated."""
    obs_dims: tuple[int, ...]
    """Observation sizes the functions accept, the default first."""
    act_dim: int
    episode_length: int
    """The registered ``max_episode_steps``."""
    terminated: TerminatedFn = never_terminated
    act_bound: float = 1.0
    """The action box is ``[-act_bound, act_bound]`` in every dimension."""
    reward_is_exact: bool = True
    """Whether ``reward`` / ``terminated`` equal ``env.step`` up to rounding."""
    planning_reward: RewardFn | None = None
    """What a planner maximizes instead of ``reward``, where the task's controller has an
    objective of its own (the first assignment's cheetah); None: ``reward``."""
    entry_point: str | None = None
    """``module:Class`` of our own environments, registered with gymnasium on import; None for
    gymnasium's own tasks."""
    kwargs: dict[str, Any] = field(default_factory=dict)
    """Keyword arguments of the registration."""
    revision: int = 1
    """The task's definition, counted up whenever a change makes old returns incomparable
    (run_info.json records it; the report marks runs made on an older one). The module that
    defines the spec says what each revision changed."""
    code: tuple[str, ...] = ()
    """Repository paths of the task's own code (the report's file list, where it cannot
    compare fingerprints)."""


__all__ = ["EnvSpec", "RewardFn", "TerminatedFn", "ctrl_cost", "never_terminated"]
