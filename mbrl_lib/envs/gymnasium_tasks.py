"""gymnasium's own MuJoCo tasks (v5), as the library plans on them: their batched rewards and
terminations, and their specs.

gymnasium's observations lack the x position, so a forward velocity is estimated from the
velocities in the observation; each function's docstring says what is exact and what is
approximated (:attr:`EnvSpec.reward_is_exact`). Adding one of gymnasium's tasks is one spec
here (and a YAML config that names it).
"""

from __future__ import annotations

import torch
from torch import Tensor

from mbrl_lib.envs.spec import EnvSpec, ctrl_cost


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
    return _mean_velocity(obs, next_obs, 8) - ctrl_cost(act, 0.1)


def _swimmer_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Swimmer-v5: ``x_velocity - 1e-4 ||a||^2``.

    Exact: the control cost. Approximate: ``x_velocity`` from the mean of ``qvel[0]``
    (observation index 3) before and after the step (correlation about 0.998 on random
    actions).
    """
    return _mean_velocity(obs, next_obs, 3) - ctrl_cost(act, 1e-4)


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
    return _mean_velocity(obs, next_obs, 5) + healthy - ctrl_cost(act, 1e-3)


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
    reward = reward - ctrl_cost(act, 0.5)
    if next_obs.shape[-1] == 105:
        reward = reward - 5e-4 * next_obs[..., 27:105].square().sum(-1)
    return reward


def _ant_terminated(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Ant-v5: not healthy (torso z outside [0.2, 1.0] or a non-finite state). Exact."""
    return ~_ant_healthy(next_obs)


def _reacher_v5_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Reacher-v5: ``-||fingertip - target|| - ||a||^2``. Exact: the observation holds the
    fingertip-target vector's x, y (indices 8:10), and both bodies sit at the same height."""
    return -torch.linalg.vector_norm(next_obs[..., 8:10], dim=-1) - ctrl_cost(act, 1.0)


def _pusher_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Pusher-v5: ``-||object - goal|| - 0.5 ||object - tip|| - 0.1 ||a||^2``. Exact: tip,
    object and goal positions are ``next_obs[..., 14:17]``, ``[17:20]``, ``[20:23]``."""
    tip, obj, goal = next_obs[..., 14:17], next_obs[..., 17:20], next_obs[..., 20:23]
    return (
        -torch.linalg.vector_norm(obj - goal, dim=-1)
        - 0.5 * torch.linalg.vector_norm(obj - tip, dim=-1)
        - ctrl_cost(act, 0.1)
    )


_CODE = ("mbrl_lib/envs/gymnasium_tasks.py",)

SPECS = (
    EnvSpec("HalfCheetah-v5", _cheetah_v5_reward, (17,), 6, 1000, reward_is_exact=False, code=_CODE),
    EnvSpec("Hopper-v5", _hopper_reward, (11,), 3, 1000, terminated=_hopper_terminated, reward_is_exact=False,
            code=_CODE),
    EnvSpec("Swimmer-v5", _swimmer_reward, (8,), 2, 1000, reward_is_exact=False, code=_CODE),
    EnvSpec("Ant-v5", _ant_reward, (105, 27), 8, 1000, terminated=_ant_terminated, reward_is_exact=False,
            code=_CODE),
    EnvSpec("Reacher-v5", _reacher_v5_reward, (10,), 2, 50, code=_CODE),
    EnvSpec("Pusher-v5", _pusher_reward, (23,), 7, 100, act_bound=2.0, code=_CODE),
)
"""Every v5 task :func:`mbrl_lib.envs.get_task` knows."""

__all__ = ["SPECS"]
