"""HalfCheetah2017-v0: the first assignment's cheetah (its starter code's ``cheetah_env.py``).

The model file is gymnasium's ``half_cheetah.xml``, the same half-cheetah model the starter
code loads. Facts of the task, as the starter code sets them:

* physics: ONE MuJoCo step (0.01 s) per action (``frame_skip = 1``); 1,000 steps an episode
  via the registered ``max_episode_steps``; never terminated.
* observation (20,) float64: ``qpos[1:]`` (8: root z, root pitch, then the six joint
  angles bthigh, bshin, bfoot, fthigh, fshin, ffoot), ``qvel`` (9), and the torso's position
  xyz (3), recomputed from the new qpos after the step.
* reset: ``qpos = init + U(-0.1, 0.1)`` and ``qvel = init + 0.1 N(0, 1)``, per component.
* reward: ``(x_after - x_before) / dt - 0.1 ||a||^2`` with ``x = qpos[0]`` and ``dt = 0.01``.
* action in ``[-1, 1]^6`` (out-of-range actions are clipped).

Which "centre of mass": the starter code reads ``get_body_com("torso")``, which in the
MuJoCo bindings of its time returned the body frame's origin (``data.xpos``), not the body's
centre of mass (``data.xipos``). This task keeps what those numbers were, the frame origin:
for the half-cheetah's root body it is ``(qpos[0], 0, 0.7 + qpos[1])`` whatever the pitch,
so ``obs[17]`` is the x position itself. That makes the planner's velocity term, the change
of ``obs[17]`` over a step divided by 0.01, exactly the reward's forward term, and it makes
the reward a function of the observations (:func:`mbrl_lib.envs.get_task` computes it
exactly). The torso's centre of mass sits 15.4 cm from that origin in the torso's frame, so
reading ``xipos`` instead would add the pitch rate times that lever arm to the velocity.

The planner of the assignment does not maximize this reward: it minimizes its own cost
(``cost_functions.py``), which :func:`mbrl_lib.envs.get_task` supplies as the task's
``planning_reward`` (its negative): per step, from the state before (``s``) and after
(``s'``), ``10 [s[5] >= 0.2] + 10 [s[6] >= 0] + 10 [s[7] >= 0] - (s'[17] - s[17]) / 0.01``,
a penalty on the front leg's pose and a reward for forward motion, with no control term.

The assignment ran on mujoco-py (MuJoCo 1.x) and gym 0.x; the model file is the same, the
simulator is not, so its absolute returns are not expected to match ours.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco import MujocoEnv
from torch import Tensor

from mbrl_lib.envs._common import check_action, preload_before_gl
from mbrl_lib.envs.spec import EnvSpec, ctrl_cost

__all__ = ["CTRL_COST", "DT", "HalfCheetah2017Env", "LEG_LIMITS", "PENALTY", "RESET_NOISE"]

RESET_NOISE: float = 0.1
CTRL_COST: float = 0.1
DT: float = 0.01
"""Seconds of one step: one physics step of the model's 0.01 s timestep."""
PENALTY: float = 10.0
LEG_LIMITS: tuple[tuple[int, float], ...] = ((5, 0.2), (6, 0.0), (7, 0.0))
"""(observation index, threshold) of the planner cost's penalties: front thigh, shin, foot."""


class HalfCheetah2017Env(MujocoEnv):
    """The first assignment's half-cheetah: 1,000 steps of 0.01 s, forward speed minus 0.1 ||a||^2.

    Observation ``(20,)``: ``[qpos[1:] (8), qvel (9), torso position xyz (3)]``.
    Action ``(6,)`` in ``[-1, 1]``, clipped; wrong shape or NaN raises ValueError.
    ``info``: ``x_position``, ``x_velocity`` (the finite difference of the step) and
    ``ctrl_cost`` after the step.
    """

    metadata = {"render_modes": ["rgb_array", "depth_array", "rgbd_tuple"], "render_fps": 100}

    def __init__(self, render_mode: str | None = None, width: int = 480, height: int = 480,
                 **kwargs: Any) -> None:
        if render_mode is not None:
            preload_before_gl()  # see its docstring: a segfault otherwise
        observation_space = spaces.Box(-np.inf, np.inf, shape=(20,), dtype=np.float64)
        if "camera_id" not in kwargs:
            kwargs.setdefault("camera_name", "track")
        MujocoEnv.__init__(self, "half_cheetah.xml", 1, observation_space=observation_space,
                           render_mode=render_mode, width=width, height=height, **kwargs)
        self._torso = self.model.body("torso").id

    def _get_obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos[1:], self.data.qvel, self.data.xpos[self._torso]])

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``clip(action)`` for one physics step.

        Returns ``(obs (20,), reward, terminated=False, truncated=False, info)``.
        """
        act = check_action(action, self.action_space)
        x_before = float(self.data.qpos[0])
        self.data.ctrl[:] = act
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        mujoco.mj_kinematics(self.model, self.data)   # body positions of the new qpos
        x_after = float(self.data.qpos[0])
        velocity = (x_after - x_before) / DT
        ctrl_cost = CTRL_COST * float(np.square(act).sum())
        info = {"x_position": x_after, "x_velocity": velocity, "ctrl_cost": ctrl_cost}
        return self._get_obs(), velocity - ctrl_cost, False, False, info

    def reset_model(self) -> np.ndarray:
        qpos = self.init_qpos + self.np_random.uniform(-RESET_NOISE, RESET_NOISE, size=self.model.nq)
        qvel = self.init_qvel + RESET_NOISE * self.np_random.standard_normal(self.model.nv)
        self.set_state(qpos, qvel)
        mujoco.mj_kinematics(self.model, self.data)
        return self._get_obs()

    def _get_reset_info(self) -> dict[str, Any]:
        return {"x_position": float(self.data.qpos[0])}


# ----------------------------------------------------------------- the task, for planning


def _cheetah_2017_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """HalfCheetah2017-v0: ``(x' - x) / 0.01 - 0.1 ||a||^2``, x being the torso's x position
    at index 17 (the root's x: see :mod:`mbrl_lib.envs.half_cheetah_2017`). Exact."""
    return (next_obs[..., 17] - obs[..., 17]) / 0.01 - ctrl_cost(act, 0.1)


def _cheetah_2017_planning_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """HalfCheetah2017-v0, the first assignment's planner: minus its per-step cost
    ``10 [s[5] >= 0.2] + 10 [s[6] >= 0] + 10 [s[7] >= 0] - (s'[17] - s[17]) / 0.01``, the
    penalties read from the state BEFORE the step; no control term."""
    penalty = (
        (obs[..., 5] >= 0.2).to(obs.dtype) + (obs[..., 6] >= 0.0).to(obs.dtype) + (obs[..., 7] >= 0.0).to(obs.dtype)
    )
    return (next_obs[..., 17] - obs[..., 17]) / 0.01 - 10.0 * penalty


SPEC = EnvSpec("mbrl_lib/HalfCheetah2017-v0", _cheetah_2017_reward, (20,), 6, 1000,
               planning_reward=_cheetah_2017_planning_reward,
               entry_point="mbrl_lib.envs.half_cheetah_2017:HalfCheetah2017Env",
               code=("mbrl_lib/envs/half_cheetah_2017.py",))
