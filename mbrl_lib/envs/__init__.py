"""Environments: registration with gymnasium and batched task functions for planning, read off
one :class:`~mbrl_lib.envs.spec.EnvSpec` per task (each environment module ends with its own;
gymnasium's tasks are in :mod:`~mbrl_lib.envs.gymnasium_tasks`).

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
from mbrl_lib.envs.spec import EnvSpec
from mbrl_lib.envs.tasks import SPECS, TaskFunctions, get_task, known_env_ids

__all__ = [
    "GOAL",
    "OBSTACLES",
    "ENV_IDS",
    "EnvSpec",
    "SPECS",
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

ENV_IDS: tuple[str, ...] = tuple(s.env_id for s in SPECS.values() if s.entry_point)
"""Our own environments' ids (registered with gymnasium on import)."""

TASK_REVISIONS: dict[str, int] = {s.env_id: s.revision for s in SPECS.values()}
"""The definition of each task (:attr:`EnvSpec.revision`), counted up whenever a change makes
old returns incomparable; run_info.json records it, and the report marks runs made on an
older one. The module that defines a task's spec says what each of its revisions changed."""


def task_revision(env_id: str) -> int:
    """The current :data:`TASK_REVISIONS` entry of ``env_id`` (1 for tasks not listed there)."""
    return TASK_REVISIONS.get(env_id, 1)


def _register_all() -> None:
    for s in SPECS.values():
        if s.entry_point and s.env_id not in registry:  # re-import (importlib.reload) must not re-register
            register(id=s.env_id, entry_point=s.entry_point, max_episode_steps=s.episode_length, kwargs=s.kwargs)


def _default_headless_gl() -> None:
    # gymnasium reads MUJOCO_GL when the first frame is rendered, so setting it here is enough
    headless = not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))
    if sys.platform.startswith("linux") and headless:
        os.environ.setdefault("MUJOCO_GL", "egl")


_default_headless_gl()
install_mujoco_warning_handler()
_register_all()
