"""Batched, differentiable-where-possible reward and termination functions for planning.

``get_task(env_id)`` returns a :class:`TaskFunctions` whose ``reward(obs, act, next_obs)`` and
``terminated(obs, act, next_obs)`` work on torch tensors of any leading batch shape
``(*B, obs_dim)``, ``(*B, act_dim)``, ``(*B, obs_dim) -> (*B,)`` (leading shapes are
broadcast), on the inputs' device and in their dtype (float32, float64, bfloat16, CUDA...).
They are what a model-based planner uses to score imagined transitions.

For ``mbrl_lib``'s own environments the functions reproduce ``env.step`` exactly (up to float
rounding). For gymnasium's v5 tasks the observation lacks the x position, so the forward
velocity is estimated from the velocities in the observation; each function's docstring says
what is exact and what is approximated, and ``TaskFunctions.reward_is_exact`` flags it. The
functions and everything else known of a task are its :class:`~mbrl_lib.envs.spec.EnvSpec`,
defined beside the environment.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from mbrl_lib.envs import gymnasium_tasks, half_cheetah, half_cheetah_2017, obstacles, reacher7dof
from mbrl_lib.envs.spec import EnvSpec, RewardFn, TerminatedFn

__all__ = ["SPECS", "TaskFunctions", "get_task", "known_env_ids"]


@dataclass(frozen=True)
class TaskFunctions:
    """Everything a planner needs to know about a task besides the dynamics.

    Attributes:
        reward: ``reward(obs (*B, obs_dim), act (*B, act_dim), next_obs (*B, obs_dim)) -> (*B,)``
            in the inputs' dtype and device.
        terminated: same signature, returns a bool tensor ``(*B,)``.
        obs_dim: observation size.
        act_dim: action size.
        act_low: lower action bounds, ``act_dim`` floats.
        act_high: upper action bounds, ``act_dim`` floats.
        episode_length: the registered ``max_episode_steps``.
        env_id: the gymnasium id.
        reward_is_exact: whether ``reward`` / ``terminated`` equal ``env.step`` up to rounding
            (False: an approximation, see the function's docstring).
        planning_reward: what a planner maximizes instead of ``reward``, same signature, where
            the task's controller has an objective of its own (the first assignment's cheetah
            minimizes its cost function, whose negative this is); None: ``reward``.
    """

    reward: RewardFn
    terminated: TerminatedFn
    obs_dim: int
    act_dim: int
    act_low: list[float]
    act_high: list[float]
    episode_length: int
    env_id: str = ""
    reward_is_exact: bool = True
    planning_reward: RewardFn | None = None

    @property
    def plan_reward(self) -> RewardFn:
        """The function planners score imagined transitions with."""
        return self.planning_reward if self.planning_reward is not None else self.reward


def _as_tensor(x: object, name: str) -> Tensor:
    if isinstance(x, Tensor):
        return x
    if isinstance(x, np.ndarray):
        return torch.from_numpy(x)
    raise TypeError(f"{name} must be a torch.Tensor (or numpy array), got {type(x).__name__}")


def _batched(
    fn: Callable[[Tensor, Tensor, Tensor], Tensor],
    obs_dims: Sequence[int],
    act_dim: int,
    is_bool: bool,
) -> Callable[[Tensor, Tensor, Tensor], Tensor]:
    """Wrap ``fn`` with input checks and broadcasting of the output to the batch shape."""

    def wrapped(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
        obs = _as_tensor(obs, "obs")
        act = _as_tensor(act, "act")
        next_obs = _as_tensor(next_obs, "next_obs")
        for name, x, dims in (("obs", obs, obs_dims), ("next_obs", next_obs, obs_dims)):
            if x.ndim == 0 or x.shape[-1] not in dims:
                raise ValueError(
                    f"{name} must have shape (*B, {' or '.join(map(str, dims))}), got {tuple(x.shape)}"
                )
        if act.ndim == 0 or act.shape[-1] != act_dim:
            raise ValueError(f"act must have shape (*B, {act_dim}), got {tuple(act.shape)}")
        if obs.shape[-1] != next_obs.shape[-1]:
            raise ValueError(
                f"obs and next_obs sizes differ: {tuple(obs.shape)} vs {tuple(next_obs.shape)}"
            )
        try:
            batch = torch.broadcast_shapes(obs.shape[:-1], act.shape[:-1], next_obs.shape[:-1])
        except RuntimeError as err:
            raise ValueError(
                "leading (batch) shapes of obs, act, next_obs do not broadcast: "
                f"{tuple(obs.shape)}, {tuple(act.shape)}, {tuple(next_obs.shape)}"
            ) from err
        out = fn(obs, act, next_obs)
        if is_bool:
            out = out.to(torch.bool)
        return out.expand(batch) if out.shape != batch else out

    wrapped.__doc__ = fn.__doc__
    wrapped.__name__ = fn.__name__
    wrapped.__qualname__ = fn.__qualname__
    return wrapped


# ---------------------------------------------------------------------------- the specs

SPECS: dict[str, EnvSpec] = {s.env_id: s for s in (
    obstacles.SPEC, *reacher7dof.SPECS, half_cheetah.SPEC, half_cheetah_2017.SPEC, *gymnasium_tasks.SPECS)}
"""Every task by id, ours first: read off the specs the environment modules define."""


def known_env_ids() -> list[str]:
    """The env ids :func:`get_task` knows, ours first."""
    return list(SPECS)


def get_task(env_id: str) -> TaskFunctions:
    """Batched reward / termination functions and shapes for ``env_id``.

    Args:
        env_id: one of :func:`known_env_ids` (e.g. ``"mbrl_lib/HalfCheetah-v0"``,
            ``"Hopper-v5"``).

    Raises:
        ValueError: unknown id (the message lists the known ones).
    """
    if env_id not in SPECS:
        raise ValueError(f"unknown env_id {env_id!r}; get_task knows: {', '.join(known_env_ids())}")
    s = SPECS[env_id]
    return TaskFunctions(
        reward=_batched(s.reward, s.obs_dims, s.act_dim, is_bool=False),
        terminated=_batched(s.terminated, s.obs_dims, s.act_dim, is_bool=True),
        obs_dim=s.obs_dims[0],
        act_dim=s.act_dim,
        act_low=[-s.act_bound] * s.act_dim,
        act_high=[s.act_bound] * s.act_dim,
        episode_length=s.episode_length,
        env_id=env_id,
        reward_is_exact=s.reward_is_exact,
        planning_reward=(None if s.planning_reward is None
                         else _batched(s.planning_reward, s.obs_dims, s.act_dim, is_bool=False)),
    )
