"""Environments: registration with gymnasium and batched task functions for planning.

Importing this package (``import mbrl_lib`` does) registers

* ``mbrl_lib/Obstacles-v0``: 2-D point navigation around obstacles, pure numpy, 100 steps;
* ``mbrl_lib/Reacher7DOF-v0``: the second assignment's 7-joint arm reaching the target
  (0.1, 0.1, 0.1) from the same pose every episode, MuJoCo, 200 steps;
* ``mbrl_lib/Reacher7DOFRandomTarget-v0``: the same arm with a random target per episode;
* ``mbrl_lib/HalfCheetah-v0``: gymnasium's half-cheetah, one physics step per action, with a
  front-leg posture penalty, 500 steps (the second assignment's);
* ``mbrl_lib/HalfCheetah2017-v0``: the first assignment's cheetah, 1,000 steps, forward speed
  minus a control cost, and a planner cost of its own;

and routes MuJoCo's warnings through a handler that drops the harmless deprecation note of
gymnasium's half-cheetah model (it otherwise goes to stderr and MUJOCO_LOG.TXT) and logs
anything else to the ``mbrl_lib.envs`` logger. On a Linux machine without a display, and only
if ``MUJOCO_GL`` is unset, it sets ``MUJOCO_GL=egl`` so that ``render_mode="rgb_array"``
works headless (gymnasium's default choice, GLFW, fails there).

>>> import gymnasium as gym, mbrl_lib
>>> env = gym.make("mbrl_lib/Obstacles-v0")
>>> task = mbrl_lib.envs.get_task("mbrl_lib/Obstacles-v0")   # batched torch reward
"""

from __future__ import annotations

import os
import sys

from gymnasium.envs.registration import register, registry

from mbrl_lib.envs._common import check_action, install_mujoco_warning_handler
from mbrl_lib.envs.obstacles import GOAL, OBSTACLES, ObstaclesEnv, draw_obstacles, is_free
from mbrl_lib.envs.tasks import TaskFunctions, get_task, known_env_ids

__all__ = [
    "GOAL",
    "OBSTACLES",
    "ENV_IDS",
    "ObstaclesEnv",
    "TASK_REVISIONS",
    "task_revision",
    "TaskFunctions",
    "check_action",
    "draw_obstacles",
    "get_task",
    "is_free",
    "known_env_ids",
]

#: our environment ids with their entry points and episode lengths
_REGISTRATIONS: dict[str, tuple[str, int, dict]] = {
    "mbrl_lib/Obstacles-v0": ("mbrl_lib.envs.obstacles:ObstaclesEnv", 100, {}),
    "mbrl_lib/Reacher7DOF-v0": ("mbrl_lib.envs.reacher7dof:Reacher7DOFEnv", 200, {}),
    "mbrl_lib/Reacher7DOFRandomTarget-v0": ("mbrl_lib.envs.reacher7dof:Reacher7DOFEnv", 200,
                                            {"target": "random"}),
    "mbrl_lib/HalfCheetah-v0": ("mbrl_lib.envs.half_cheetah:HalfCheetahEnv", 500, {}),
    "mbrl_lib/HalfCheetah2017-v0": ("mbrl_lib.envs.half_cheetah_2017:HalfCheetah2017Env", 1000, {}),
}
ENV_IDS: tuple[str, ...] = tuple(_REGISTRATIONS)

TASK_REVISIONS: dict[str, int] = {
    "mbrl_lib/Obstacles-v0": 2,
    "mbrl_lib/Reacher7DOF-v0": 3,
    "mbrl_lib/Reacher7DOFRandomTarget-v0": 3,
    "mbrl_lib/HalfCheetah-v0": 1,
}
"""The definition of each of our tasks, counted up whenever a change makes old returns
incomparable; run_info.json records it, and the report marks runs made on an older one.

Revision 2 (both made faithful to the second assignment): Obstacles-v0 starts in the
assignment's region x in [-0.99, 0.59], y in [0.26, 0.99] (revision 1: a corner of it,
x in [-0.95, -0.5], y in [0.5, 0.95]); Reacher7DOF-v0 is the assignment's arm (pusher.xml's
chain, frame skip 2, fixed target (0.1, 0.1, 0.1), zero start pose), where revision 1 was a
model written for this library (frame skip 5, random target, noisy start).

Revision 3: Reacher7DOF-v0 weighs what the assignment's arm weighs (every geom at MuJoCo's
default density 1000, where revision 2 kept pusher.xml's 300: links and inertias 0.3x)."""


def task_revision(env_id: str) -> int:
    """The current :data:`TASK_REVISIONS` entry of ``env_id`` (1 for tasks not listed there)."""
    return TASK_REVISIONS.get(env_id, 1)


def _register_all() -> None:
    for env_id, (entry_point, max_steps, kwargs) in _REGISTRATIONS.items():
        if env_id not in registry:  # re-import (e.g. importlib.reload) must not re-register
            register(id=env_id, entry_point=entry_point, max_episode_steps=max_steps, kwargs=kwargs)


def _default_headless_gl() -> None:
    # gymnasium reads MUJOCO_GL when the first frame is rendered, so setting it here is enough
    headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if sys.platform.startswith("linux") and headless:
        os.environ.setdefault("MUJOCO_GL", "egl")


_default_headless_gl()
install_mujoco_warning_handler()
_register_all()
