"""HalfCheetah-v0: gymnasium's half-cheetah model with the course's shaped running reward.

The model file is the one gymnasium ships (``gymnasium/envs/mujoco/assets/half_cheetah.xml``),
loaded at run time.

* physics: ONE MuJoCo step (0.01 s) per action (``frame_skip = 1``); 500 steps (5 s) an
  episode via the registered ``max_episode_steps``.
* observation (21,) float64: qpos (9, including the root x position), qvel (9), and the
  centre of mass of the torso body (``data.xipos`` of ``torso``: the torso's own mass
  centre, not the whole robot's), recomputed from the new qpos after the step. The course's
  environment reads ``get_body_com("torso")`` there, which is the torso body's frame origin
  (``data.xpos``), not its centre of mass: a known difference, kept because changing the
  observation would redefine the task under the committed cheetah runs. The reward does not
  read these components, and both are functions of qpos[:3] (root x, z and pitch), which the
  observation holds: the centre of mass is a fixed 15.4 cm from the frame origin in the
  torso's frame (``model.body_ipos``), so the two observations carry the same information.
  qpos order: rootx, rootz, rooty, bthigh, bshin, bfoot, fthigh, fshin, ffoot.
* action in ``[-1, 1]^6`` (out-of-range actions are clipped).
* reward, all from the NEW observation: ``qvel[0]`` (forward velocity) minus 10 for each of
  front thigh angle ``qpos[6] > 0.2``, front shin angle ``qpos[7] > 0``, front foot angle
  ``qpos[8] > 0``. Never terminated.
* reset as gymnasium's HalfCheetah: qpos + uniform noise in ``[-0.1, 0.1]``, qvel + normal
  noise with standard deviation 0.1.
"""

from __future__ import annotations

from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces
from gymnasium.envs.mujoco import MujocoEnv
from torch import Tensor

from mbrl_lib.envs._common import check_action, preload_before_gl
from mbrl_lib.envs.spec import EnvSpec

__all__ = ["HalfCheetahEnv"]

FRAME_SKIP: int = 1
RESET_NOISE: float = 0.1
PENALTY: float = 10.0
# (qpos index, threshold): a penalty of 10 when the angle exceeds the threshold
LEG_LIMITS: tuple[tuple[int, float], ...] = ((6, 0.2), (7, 0.0), (8, 0.0))


class HalfCheetahEnv(MujocoEnv):
    """Half-cheetah with one physics step per action and a penalty on the front leg's pose.

    Observation ``(21,)``: ``[qpos (9), qvel (9), torso centre of mass xyz (3)]``.
    Action ``(6,)`` in ``[-1, 1]``, clipped; wrong shape or NaN raises ValueError.
    ``info``: ``x_position``, ``x_velocity`` and ``leg_penalty`` after the step.

    Args:
        render_mode: ``None``, ``"rgb_array"``, ``"depth_array"`` or ``"rgbd_tuple"``
            (no ``"human"``, see :class:`~mbrl_lib.envs.reacher7dof.Reacher7DOFEnv`). Frames
            come from the model's ``track`` camera, which follows the robot (the free default
            camera does not). Headless rendering works with ``MUJOCO_GL=egl``.
        width, height: frame size in pixels.
        **kwargs: passed on to :class:`gymnasium.envs.mujoco.MujocoEnv`.
    """

    metadata = {
        "render_modes": ["rgb_array", "depth_array", "rgbd_tuple"],
        "render_fps": 100,
    }

    def __init__(
        self, render_mode: str | None = None, width: int = 480, height: int = 480, **kwargs: Any
    ) -> None:
        if render_mode is not None:
            preload_before_gl()  # see its docstring: a segfault otherwise
        observation_space = spaces.Box(-np.inf, np.inf, shape=(21,), dtype=np.float64)
        if "camera_id" not in kwargs:
            kwargs.setdefault("camera_name", "track")
        MujocoEnv.__init__(
            self,
            "half_cheetah.xml",
            FRAME_SKIP,
            observation_space=observation_space,
            render_mode=render_mode,
            width=width,
            height=height,
            **kwargs,
        )
        self._torso = self.model.body("torso").id

    def _get_obs(self) -> np.ndarray:
        return np.concatenate([self.data.qpos, self.data.qvel, self.data.xipos[self._torso]])

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``clip(action)`` for one physics step.

        Returns ``(obs (21,), reward, terminated=False, truncated=False, info)``.
        """
        act = check_action(action, self.action_space)
        self.data.ctrl[:] = act
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        # recompute body positions for the new qpos (mj_step leaves them one step behind)
        mujoco.mj_kinematics(self.model, self.data)
        obs = self._get_obs()
        penalty = PENALTY * sum(float(obs[i] > limit) for i, limit in LEG_LIMITS)
        reward = float(obs[9]) - penalty
        info = {"x_position": float(obs[0]), "x_velocity": float(obs[9]), "leg_penalty": penalty}
        return obs, reward, False, False, info

    def reset_model(self) -> np.ndarray:
        qpos = self.init_qpos + self.np_random.uniform(
            -RESET_NOISE, RESET_NOISE, size=self.model.nq
        )
        qvel = self.init_qvel + RESET_NOISE * self.np_random.standard_normal(self.model.nv)
        self.set_state(qpos, qvel)
        return self._get_obs()

    def _get_reset_info(self) -> dict[str, Any]:
        return {"x_position": float(self.data.qpos[0])}


# ----------------------------------------------------------------- the task, for planning


def _cheetah_v0_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """HalfCheetah-v0: ``qvel[0]`` (index 9) minus 10 for each of front thigh (index 6) > 0.2,
    front shin (7) > 0, front foot (8) > 0, all from ``next_obs``. Exact."""
    penalty = (
        (next_obs[..., 6] > 0.2).to(next_obs.dtype)
        + (next_obs[..., 7] > 0.0).to(next_obs.dtype)
        + (next_obs[..., 8] > 0.0).to(next_obs.dtype)
    )
    return next_obs[..., 9] - 10.0 * penalty


SPEC = EnvSpec("mbrl_lib/HalfCheetah-v0", _cheetah_v0_reward, (21,), 6, 500,
               entry_point="mbrl_lib.envs.half_cheetah:HalfCheetahEnv", code=("mbrl_lib/envs/half_cheetah.py",))
