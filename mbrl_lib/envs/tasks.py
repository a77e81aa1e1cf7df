"""Batched, differentiable-where-possible reward and termination functions for planning.

``get_task(env_id)`` returns a :class:`TaskFunctions` whose ``reward(obs, act, next_obs)`` and
``terminated(obs, act, next_obs)`` work on torch tensors of any leading batch shape
``(*B, obs_dim)``, ``(*B, act_dim)``, ``(*B, obs_dim) -> (*B,)`` (leading shapes are
broadcast), on the inputs' device and in their dtype (float32, float64, bfloat16, CUDA...).
They are what a model-based planner uses to score imagined transitions.

For ``mbrl_lib``'s own environments the functions reproduce ``env.step`` exactly (up to float
rounding). For gymnasium's v5 tasks the observation lacks the x position, so the forward
velocity is estimated from the velocities in the observation; each function's docstring says
what is exact and what is approximated, and ``TaskFunctions.reward_is_exact`` flags it.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

__all__ = ["TaskFunctions", "get_task", "known_env_ids"]

RewardFn = Callable[[Tensor, Tensor, Tensor], Tensor]
TerminatedFn = Callable[[Tensor, Tensor, Tensor], Tensor]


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


def _never(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Never terminated: a bool tensor of False, shape ``(*B,)``."""
    return torch.zeros(next_obs.shape[:-1], dtype=torch.bool, device=next_obs.device)


def _ctrl_cost(act: Tensor, weight: float) -> Tensor:
    return weight * act.square().sum(-1)


# --------------------------------------------------------------------------- mbrl_lib tasks


def _obstacles_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Obstacles-v0: ``-||next (x, y) - goal||``, goal read from ``next_obs[..., 2:4]``. Exact."""
    return -torch.linalg.vector_norm(next_obs[..., 0:2] - next_obs[..., 2:4], dim=-1)


def _obstacles_terminated(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Obstacles-v0: the new position is closer than 0.1 to the goal. Exact.

    The assignment's reward function also marks states outside ``[-0.99, 0.99]^2`` as done,
    but its planner ignores ``dones``, and the real point never gets there (such moves are
    refused). Our planners stop counting rewards once an imagined episode terminates, so the
    same rule here would make leaving the square in imagination look like an escape from the
    negative rewards: it is left out on purpose.
    """
    return torch.linalg.vector_norm(next_obs[..., 0:2] - next_obs[..., 2:4], dim=-1) < 0.1


def _reacher7dof_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Reacher7DOF-v0: ``-10 ||fingertip - target||`` from ``next_obs[..., 14:17]`` and
    ``next_obs[..., 17:20]``. Exact."""
    return -10.0 * torch.linalg.vector_norm(next_obs[..., 14:17] - next_obs[..., 17:20], dim=-1)


def _cheetah_v0_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """HalfCheetah-v0: ``qvel[0]`` (index 9) minus 10 for each of front thigh (index 6) > 0.2,
    front shin (7) > 0, front foot (8) > 0, all from ``next_obs``. Exact."""
    penalty = (
        (next_obs[..., 6] > 0.2).to(next_obs.dtype)
        + (next_obs[..., 7] > 0.0).to(next_obs.dtype)
        + (next_obs[..., 8] > 0.0).to(next_obs.dtype)
    )
    return next_obs[..., 9] - 10.0 * penalty


def _cheetah_2017_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """HalfCheetah2017-v0: ``(x' - x) / 0.01 - 0.1 ||a||^2``, x being the torso's x position
    at index 17 (the root's x: see :mod:`mbrl_lib.envs.half_cheetah_2017`). Exact."""
    return (next_obs[..., 17] - obs[..., 17]) / 0.01 - _ctrl_cost(act, 0.1)


def _cheetah_2017_planning_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """HalfCheetah2017-v0, the first assignment's planner: minus its per-step cost
    ``10 [s[5] >= 0.2] + 10 [s[6] >= 0] + 10 [s[7] >= 0] - (s'[17] - s[17]) / 0.01``, the
    penalties read from the state BEFORE the step; no control term."""
    penalty = (
        (obs[..., 5] >= 0.2).to(obs.dtype) + (obs[..., 6] >= 0.0).to(obs.dtype) + (obs[..., 7] >= 0.0).to(obs.dtype)
    )
    return (next_obs[..., 17] - obs[..., 17]) / 0.01 - 10.0 * penalty


# --------------------------------------------------------------------- gymnasium v5 tasks


def _mean_velocity(obs: Tensor, next_obs: Tensor, index: int) -> Tensor:
    """Trapezoid estimate of the mean x velocity over the step: ``(v_t + v_{t+1}) / 2``.

    gymnasium rewards ``(x_{t+1} - x_t) / dt``, but x is not in the observation; the average of
    the velocities at both ends of the step is a far better estimate of that finite difference
    than ``v_{t+1}`` alone (measured correlation 0.96-0.9999 vs 0.93-0.99).
    """
    return 0.5 * (obs[..., index] + next_obs[..., index])


def _cheetah_v5_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """HalfCheetah-v5: ``x_velocity - 0.1 ||a||^2``.

    Exact: the control cost. Approximate: ``x_velocity`` (a finite difference of the root x
    position over dt = 0.05 s in gymnasium) is estimated as the mean of ``qvel[0]``
    (observation index 8) before and after the step. Measured on random actions: correlation
    with the true reward about 0.96, RMS error about 0.18.
    """
    return _mean_velocity(obs, next_obs, 8) - _ctrl_cost(act, 0.1)


def _swimmer_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Swimmer-v5: ``x_velocity - 1e-4 ||a||^2``.

    Exact: the control cost. Approximate: ``x_velocity`` from the mean of ``qvel[0]``
    (observation index 3) before and after the step (correlation about 0.998 on random
    actions).
    """
    return _mean_velocity(obs, next_obs, 3) - _ctrl_cost(act, 1e-4)


def _hopper_healthy(next_obs: Tensor) -> Tensor:
    # observation: qpos[1:] (z, angle, 3 joints) then clip(qvel, -10, 10) (6)
    z, angle = next_obs[..., 0], next_obs[..., 1]
    state_ok = (next_obs[..., 1:].abs() < 100.0).all(-1)
    return state_ok & (z > 0.7) & (angle > -0.2) & (angle < 0.2)


def _hopper_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Hopper-v5: ``x_velocity + 1 [healthy] - 1e-3 ||a||^2``.

    Exact: the control cost and the healthy bonus (from the new state, see
    ``terminated``). Approximate: ``x_velocity`` from the mean of ``qvel[0]`` (observation
    index 5) before and after the step; the observation's velocities are clipped to [-10, 10]
    (correlation about 0.9999 on random actions).
    """
    healthy = _hopper_healthy(next_obs).to(next_obs.dtype)
    return _mean_velocity(obs, next_obs, 5) + healthy - _ctrl_cost(act, 1e-3)


def _hopper_terminated(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Hopper-v5: not healthy, i.e. not (z > 0.7, |angle| < 0.2, |qpos[2:], qvel| < 100).

    Exact from the observation except for the ``|qvel| < 100`` check: the observation clips
    velocities to [-10, 10], so a velocity above 100 (a simulation blowing up) is missed.
    """
    return ~_hopper_healthy(next_obs)


def _ant_healthy(next_obs: Tensor) -> Tensor:
    # observation: qpos[2:] (13, z first), qvel (14), clipped cfrc_ext[1:] (78, optional)
    z = next_obs[..., 0]
    finite = torch.isfinite(next_obs[..., :27]).all(-1)
    return finite & (z >= 0.2) & (z <= 1.0)


def _ant_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Ant-v5: ``x_velocity + 1 [healthy] - 0.5 ||a||^2 - 5e-4 ||clip(cfrc_ext, -1, 1)||^2``.

    Exact: control cost, healthy bonus (z in [0.2, 1], state finite) and the contact cost,
    which is read from the clipped external forces in ``next_obs[..., 27:105]`` (the world
    body's entry, left out of the observation, is zero). With a 27-dim observation
    (``include_cfrc_ext_in_observation=False``) the contact cost is left out.
    Approximate: ``x_velocity`` (finite difference of the torso's x) from the mean of the
    free joint's x velocity (observation index 13) before and after the step (correlation
    about 0.99 on random actions).
    """
    reward = _mean_velocity(obs, next_obs, 13) + _ant_healthy(next_obs).to(next_obs.dtype)
    reward = reward - _ctrl_cost(act, 0.5)
    if next_obs.shape[-1] == 105:
        reward = reward - 5e-4 * next_obs[..., 27:105].square().sum(-1)
    return reward


def _ant_terminated(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Ant-v5: not healthy (torso z outside [0.2, 1.0] or a non-finite state). Exact."""
    return ~_ant_healthy(next_obs)


def _reacher_v5_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Reacher-v5: ``-||fingertip - target|| - ||a||^2``. Exact: the observation holds the
    fingertip-target vector's x, y (indices 8:10), and both bodies sit at the same height."""
    return -torch.linalg.vector_norm(next_obs[..., 8:10], dim=-1) - _ctrl_cost(act, 1.0)


def _pusher_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Pusher-v5: ``-||object - goal|| - 0.5 ||object - tip|| - 0.1 ||a||^2``. Exact: tip,
    object and goal positions are ``next_obs[..., 14:17]``, ``[17:20]``, ``[20:23]``."""
    tip, obj, goal = next_obs[..., 14:17], next_obs[..., 17:20], next_obs[..., 20:23]
    return (
        -torch.linalg.vector_norm(obj - goal, dim=-1)
        - 0.5 * torch.linalg.vector_norm(obj - tip, dim=-1)
        - _ctrl_cost(act, 0.1)
    )


# ---------------------------------------------------------------------------- registry

# env_id: (reward, terminated, obs_dims accepted (first is the default), act_dim, act bound,
#          episode_length, exact)
_SPECS: dict[str, tuple[RewardFn, TerminatedFn, tuple[int, ...], int, float, int, bool]] = {
    "mbrl_lib/Obstacles-v0": (_obstacles_reward, _obstacles_terminated, (4,), 2, 1.0, 100, True),
    "mbrl_lib/Reacher7DOF-v0": (_reacher7dof_reward, _never, (20,), 7, 1.0, 200, True),
    "mbrl_lib/Reacher7DOFRandomTarget-v0": (_reacher7dof_reward, _never, (20,), 7, 1.0, 200, True),
    "mbrl_lib/HalfCheetah-v0": (_cheetah_v0_reward, _never, (21,), 6, 1.0, 500, True),
    "mbrl_lib/HalfCheetah2017-v0": (_cheetah_2017_reward, _never, (20,), 6, 1.0, 1000, True),
    "HalfCheetah-v5": (_cheetah_v5_reward, _never, (17,), 6, 1.0, 1000, False),
    "Hopper-v5": (_hopper_reward, _hopper_terminated, (11,), 3, 1.0, 1000, False),
    "Swimmer-v5": (_swimmer_reward, _never, (8,), 2, 1.0, 1000, False),
    "Ant-v5": (_ant_reward, _ant_terminated, (105, 27), 8, 1.0, 1000, False),
    "Reacher-v5": (_reacher_v5_reward, _never, (10,), 2, 1.0, 50, True),
    "Pusher-v5": (_pusher_reward, _never, (23,), 7, 2.0, 100, True),
}


_PLANNING_REWARDS: dict[str, RewardFn] = {"mbrl_lib/HalfCheetah2017-v0": _cheetah_2017_planning_reward}
"""Tasks whose controller maximizes something else than the reward (TaskFunctions.planning_reward)."""


def known_env_ids() -> list[str]:
    """The env ids :func:`get_task` knows, ours first."""
    return list(_SPECS)


def get_task(env_id: str) -> TaskFunctions:
    """Batched reward / termination functions and shapes for ``env_id``.

    Args:
        env_id: one of :func:`known_env_ids` (e.g. ``"mbrl_lib/HalfCheetah-v0"``,
            ``"Hopper-v5"``).

    Raises:
        ValueError: unknown id (the message lists the known ones).
    """
    if env_id not in _SPECS:
        raise ValueError(f"unknown env_id {env_id!r}; get_task knows: {', '.join(known_env_ids())}")
    reward, terminated, obs_dims, act_dim, bound, length, exact = _SPECS[env_id]
    planning = _PLANNING_REWARDS.get(env_id)
    return TaskFunctions(
        reward=_batched(reward, obs_dims, act_dim, is_bool=False),
        terminated=_batched(terminated, obs_dims, act_dim, is_bool=True),
        obs_dim=obs_dims[0],
        act_dim=act_dim,
        act_low=[-bound] * act_dim,
        act_high=[bound] * act_dim,
        episode_length=length,
        env_id=env_id,
        reward_is_exact=exact,
        planning_reward=None if planning is None else _batched(planning, obs_dims, act_dim, is_bool=False),
    )
