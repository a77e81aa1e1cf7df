"""Reacher7DOF: the second assignment's 7-joint arm, in zero gravity, reaching a target point.

The arm is the PR2-style arm of gymnasium's ``pusher.xml`` asset (bodies
``r_shoulder_pan_link`` ... ``r_wrist_roll_link``: the same link offsets, joint axes and
joint ranges), rebuilt at run time with :class:`mujoco.MjSpec` into the assignment's
reacher (:func:`build_model` lists every change). Facts of the task:

* physics: zero gravity, timestep 0.01 s, Euler integrator, 100 solver iterations;
  ``frame_skip = 2``, so one step is 0.02 s; 200 steps an episode (registered
  ``max_episode_steps``); never terminated.
* joints: armature 0.004; damping 2.0 on shoulder pan and shoulder lift, 0.8 on the other
  five. Motors: control range ``[-1, 1]``, gear 20 on shoulder pan, 10 on the other six.
* contacts: only between the fingertip sphere (radius 0.08, at x = 0.03 in the wrist-roll
  body) and the table plane at z = -0.425; every other geom has contype = conaffinity = 0.
* observation (20,) float64: qpos (7), qvel / 10 (7), fingertip xyz (3), target xyz (3).
  The fingertip is the site ``finger`` at the origin of the wrist-roll body; the target is
  the world site ``target``, moved by setting its position.
* action in ``[-1, 1]^7`` (out-of-range actions are clipped).
* reward = ``-10 ||fingertip - target||`` from the new observation.
* reset: qpos and qvel at the model's initial values (all zero, no noise); a target is drawn
  uniformly in ``x in [-0.3, 0.3], y in [-0.2, 0.2], z in [-0.25, 0.25]`` and, as in the
  assignment, replaced by ``(0.1, 0.1, 0.1)``; then one step with a zero action is taken
  and its observation returned. So with the default ``target="fixed"`` every episode starts
  from the same pose with the same target (the setting of the assignment's expected -300
  to -250); ``target="random"`` (id ``mbrl_lib/Reacher7DOFRandomTarget-v0``) keeps the drawn
  target instead.

* mass: every arm geom at density 1000 kg/m^3 (:data:`GEOM_DENSITY`, MuJoCo's default, which
  the assignment's arm leaves in force), with masses and inertias computed from the geoms.
  Compiled link masses in kg: shoulder pan 24.31, shoulder lift 10.47, upper arm roll 0.285,
  upper arm 5.43, elbow flex 1.357, forearm roll 0.285, forearm 2.809, wrist flex 0.0168,
  wrist roll 2.145 (with the fingertip sphere). Task revision 2 kept ``pusher.xml``'s density
  of 300, an arm 0.3x as heavy.

Compiled fields that shape the dynamics and come from ``pusher.xml`` or MuJoCo's defaults,
read back from the model (``tests/test_envs.py`` pins them): geom friction ``(0.8, 0.1, 0.1)``,
margin 0.002, condim 1 (frictionless normal contact, so the friction values never act),
solref ``(0.02, 1)`` and solimp ``(0.9, 0.95, 0.001, 0.5, 2)`` on the fingertip and the table;
no dof frictionloss; plain motors (gain type fixed, no bias, no activation dynamics);
options cone pyramidal, impratio 1, tolerance 1e-8, jacobian auto, Newton solver; geom sizes
and positions as in ``pusher.xml``. The assignment's own model file is not in this
repository: these fields are kept as the shared asset has them, and they are the ones to check
first if the arm is ever compared against that file again.

One difference is kept on purpose: MuJoCo computes site positions at the start of a physics
step, so after ``mj_step`` they are one physics step (0.01 s) behind qpos. Here they are
recomputed (``mj_kinematics``) so that the fingertip in an observation belongs to the joint
angles in the same observation, which is what a model of the state should see.
"""

from __future__ import annotations

import os
from typing import Any

import gymnasium
import mujoco
import numpy as np
import torch
from gymnasium import spaces
from gymnasium.envs.mujoco import MujocoEnv
from torch import Tensor

from mbrl_lib.envs._common import check_action, preload_before_gl
from mbrl_lib.envs.spec import EnvSpec

__all__ = ["FIXED_TARGET", "TARGET_HIGH", "TARGET_LOW", "Reacher7DOFEnv", "build_model"]

PUSHER_XML = os.path.join(os.path.dirname(gymnasium.__file__), "envs", "mujoco", "assets", "pusher.xml")
TARGET_LOW: tuple[float, float, float] = (-0.3, -0.2, -0.25)
TARGET_HIGH: tuple[float, float, float] = (0.3, 0.2, 0.25)
FIXED_TARGET: tuple[float, float, float] = (0.1, 0.1, 0.1)
FRAME_SKIP: int = 2
DISTANCE_WEIGHT: float = 10.0
ARM_JOINTS: tuple[str, ...] = (
    "r_shoulder_pan_joint", "r_shoulder_lift_joint", "r_upper_arm_roll_joint", "r_elbow_flex_joint",
    "r_forearm_roll_joint", "r_wrist_flex_joint", "r_wrist_roll_joint",
)
DAMPING: dict[str, float] = {"r_shoulder_pan_joint": 2.0, "r_shoulder_lift_joint": 2.0}
"""Joint damping where it is not 0.8."""
GEAR: dict[str, float] = {"r_shoulder_pan_joint": 20.0}
"""Motor gear where it is not 10."""
TABLE_Z: float = -0.425
GEOM_DENSITY: float = 1000.0
"""kg/m^3 of every arm geom. The assignment's arm sets no density, so MuJoCo's default of 1000
applies; ``pusher.xml``'s default class sets 300, which made every link (and its inertia)
0.3x the assignment's until task revision 3. Masses and inertias follow from the geoms
(``inertiafromgeom``), so this one number sets them all."""

_CAMERA = {
    "distance": 1.9,
    "azimuth": 135.0,
    "elevation": -30.0,
    "lookat": np.array([0.25, -0.25, 0.0]),
}


def build_model(width: int = 480, height: int = 480) -> mujoco.MjModel:
    """gymnasium's ``pusher.xml`` turned into the assignment's reacher (module docstring).

    Changes to the asset: the object and goal bodies and the gripper (``tips_arm`` and its
    three capsules) are removed; options, armature, damping, motors and contacts are set as
    listed above; the table moves to z = -0.425; the fingertip sphere, the ``finger`` site
    and the world ``target`` site are added.
    """
    spec = mujoco.MjSpec.from_file(PUSHER_XML)
    spec.modelname = "reacher7dof"
    for name in ("object", "goal"):
        spec.delete(spec.body(name))
    wrist = spec.body("r_wrist_roll_link")
    spec.delete(spec.body("tips_arm"))
    for geom in list(wrist.geoms):                   # the gripper's three capsules
        spec.delete(geom)
    spec.option.gravity = [0.0, 0.0, 0.0]
    spec.option.timestep = 0.01
    spec.option.integrator = mujoco.mjtIntegrator.mjINT_EULER
    spec.option.iterations = 100
    for joint in spec.joints:
        joint.armature = 0.004
        joint.damping = [DAMPING.get(joint.name, 0.8), 0.0, 0.0]   # (linear, higher-order terms)
    for motor in spec.actuators:
        motor.ctrlrange = [-1.0, 1.0]
        motor.gear[0] = GEAR.get(motor.target, 10.0)
    for geom in spec.geoms:
        geom.contype = geom.conaffinity = 0
        geom.density = GEOM_DENSITY      # pusher.xml's default class says 300 (see GEOM_DENSITY)
    table = spec.geom("table")
    table.pos = [table.pos[0], table.pos[1], TABLE_Z]
    table.contype = table.conaffinity = 1
    wrist.add_geom(name="fingertip", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.08, 0, 0],
                   pos=[0.03, 0.0, 0.0], contype=1, conaffinity=1, density=GEOM_DENSITY, rgba=[0.85, 0.35, 0.2, 1.0])
    wrist.add_site(name="finger", pos=[0.0, 0.0, 0.0], size=[0.01, 0, 0])
    spec.worldbody.add_site(name="target", pos=list(FIXED_TARGET), size=[0.04, 0, 0],
                            rgba=[0.1, 0.7, 0.2, 1.0])
    spec.visual.global_.offwidth = max(int(width), 480)
    spec.visual.global_.offheight = max(int(height), 480)
    return spec.compile()


class Reacher7DOFEnv(MujocoEnv):
    """The assignment's 7-DOF reacher; reward ``-10 x`` fingertip-target distance.

    Observation ``(20,)``: ``[qpos (7), qvel / 10 (7), fingertip xyz (3), target xyz (3)]``.
    Action ``(7,)`` in ``[-1, 1]``, clipped; wrong shape or NaN raises ValueError.
    ``info``: ``distance`` (fingertip to target after the step).

    Args:
        target: ``"fixed"`` (the assignment: every episode's target is (0.1, 0.1, 0.1)) or
            ``"random"`` (uniform in the box ``TARGET_LOW``-``TARGET_HIGH``).
        render_mode: ``None``, ``"rgb_array"``, ``"depth_array"`` or ``"rgbd_tuple"``
            (``"human"`` is not declared: gymnasium's check_env would open a window, which
            aborts on a headless machine). Headless rendering works with ``MUJOCO_GL=egl``.
        width, height: frame size in pixels.
        **kwargs: passed on to :class:`gymnasium.envs.mujoco.MujocoEnv` (e.g. ``camera_name``).
    """

    metadata = {
        "render_modes": ["rgb_array", "depth_array", "rgbd_tuple"],
        "render_fps": 50,
    }

    def __init__(
        self, target: str = "fixed", render_mode: str | None = None, width: int = 480, height: int = 480,
        **kwargs: Any,
    ) -> None:
        if target not in ("fixed", "random"):
            raise ValueError(f"target must be 'fixed' (the assignment's) or 'random', got {target!r}")
        self.target_mode = target
        if render_mode is not None:
            preload_before_gl()  # see its docstring: a segfault otherwise
        kwargs.setdefault("default_camera_config", _CAMERA)
        MujocoEnv.__init__(
            self,
            PUSHER_XML,          # read by _initialize_simulation below, through MjSpec
            FRAME_SKIP,
            observation_space=None,
            render_mode=render_mode,
            width=width,
            height=height,
            **kwargs,
        )
        self._finger = self.model.site("finger").id
        self._target_site = self.model.site("target").id
        self.observation_space = self._observation_bounds()

    def _initialize_simulation(self) -> tuple[mujoco.MjModel, mujoco.MjData]:
        model = build_model(self.width, self.height)
        return model, mujoco.MjData(model)

    def _observation_bounds(self) -> spaces.Box:
        """Finite bounds that hold by construction (every part of the observation is bounded).

        Joint angles: the joint ranges widened by 0.5 rad (limits are soft constraints).
        Velocities / 10: +-100, i.e. 1000 rad/s (far above what the damping allows).
        Fingertip: a cube of half-side 1.5 m around the shoulder (the arm reaches about 0.8 m).
        Target: its sampling box (which holds the fixed target).
        """
        joint_lo, joint_hi = self.model.jnt_range.T
        shoulder = self.model.body("r_shoulder_pan_link").pos
        low = np.concatenate([joint_lo - 0.5, np.full(7, -100.0), shoulder - 1.5, TARGET_LOW])
        high = np.concatenate([joint_hi + 0.5, np.full(7, 100.0), shoulder + 1.5, TARGET_HIGH])
        return spaces.Box(low=low, high=high, dtype=np.float64)

    @property
    def target(self) -> np.ndarray:
        return self.model.site_pos[self._target_site].copy()

    def _get_obs(self) -> np.ndarray:
        return np.concatenate(
            [
                self.data.qpos,
                self.data.qvel / 10.0,
                self.data.site_xpos[self._finger],
                self.model.site_pos[self._target_site],
            ]
        )

    def _distance(self) -> float:
        return float(np.linalg.norm(self.data.site_xpos[self._finger] - self.model.site_pos[self._target_site]))

    def _advance(self, act: np.ndarray) -> None:
        self.data.ctrl[:] = act
        mujoco.mj_step(self.model, self.data, nstep=self.frame_skip)
        # bring site positions up to date with the new qpos (see the module docstring)
        mujoco.mj_kinematics(self.model, self.data)

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Apply ``clip(action)`` for ``frame_skip`` physics steps.

        Returns ``(obs (20,), reward, terminated=False, truncated=False, info)``.
        """
        self._advance(check_action(action, self.action_space))
        distance = self._distance()
        return self._get_obs(), -DISTANCE_WEIGHT * distance, False, False, {"distance": distance}

    def reset_model(self) -> np.ndarray:
        self.set_state(self.init_qpos, self.init_qvel)
        drawn = self.np_random.uniform(TARGET_LOW, TARGET_HIGH)   # drawn in both modes, as there
        self.model.site_pos[self._target_site] = drawn if self.target_mode == "random" else FIXED_TARGET
        self._advance(np.zeros(self.model.nu))                     # the assignment's zero-action step
        return self._get_obs()

    def _get_reset_info(self) -> dict[str, Any]:
        return {"distance": self._distance()}


# ----------------------------------------------------------------- the task, for planning


def _reacher7dof_reward(obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
    """Reacher7DOF-v0: ``-10 ||fingertip - target||`` from ``next_obs[..., 14:17]`` and
    ``next_obs[..., 17:20]``. Exact."""
    return -10.0 * torch.linalg.vector_norm(next_obs[..., 14:17] - next_obs[..., 17:20], dim=-1)


# revision 2: the assignment's arm (pusher.xml's chain, frame skip 2, fixed target
# (0.1, 0.1, 0.1), zero start pose), where revision 1 was a model written for this library
# (frame skip 5, random target, noisy start); revision 3: it weighs what the assignment's arm
# weighs (every geom at MuJoCo's default density 1000, where revision 2 kept pusher.xml's 300:
# links and inertias 0.3x)
SPECS = tuple(
    EnvSpec(env_id, _reacher7dof_reward, (20,), 7, 200, entry_point="mbrl_lib.envs.reacher7dof:Reacher7DOFEnv",
            kwargs=kwargs, revision=3, code=("mbrl_lib/envs/reacher7dof.py",))
    for env_id, kwargs in (("mbrl_lib/Reacher7DOF-v0", {}), ("mbrl_lib/Reacher7DOFRandomTarget-v0", {"target": "random"}))
)
