"""Obstacles: a point that navigates around five rectangles to a goal (pure numpy).

The map (y points up; the book draws it with :func:`draw_obstacles`)::

    (-0.99, 0.99) +-----------------------------+ (0.99, 0.99)
                  | start  ###                  |
                  | region ###        ###       |
                  |  ##          ###  ###       |
                  |  ##          ###            |
                  |                      goal * |
                  +-----------------------------+

* state = observation = ``(x, y, goal_x, goal_y)``, float32. The position is kept in float32,
  so the observation is the whole Markov state, bit for bit.
* action in ``[-1, 1]^2`` (out-of-range actions are clipped); the point moves by
  ``action / 10``. A move whose end point lies inside an obstacle or outside the open square
  ``(-0.99, 0.99)^2`` is refused: the point stays where it is.
* reward = ``-||new position - goal||``; terminated when that distance is below 0.1.
* start: uniform in ``x in [-0.99, 0.59], y in [0.26, 0.99]``, redrawn until valid (inside
  the open square and outside every obstacle), as in the assignment.
* 100 steps an episode: the registered ``max_episode_steps`` truncates (``env.unwrapped``
  never truncates by itself, like gymnasium's own environments).

The obstacles, the goal (0.7, -0.8), the action scale (0.1 after clipping to [-1, 1]), the
refused moves (strict inequalities: edges are free) and the reward are the assignment's.
Kept different: the position is stored in float32 (the assignment keeps float64), so that the
float32 observation is the whole state, bit for bit; and the assignment's reward function also
calls a state outside ``[-0.99, 0.99]^2`` done, which the real point never reaches and which
the batched termination used for planning leaves out (see ``mbrl_lib.envs.tasks``).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium import spaces
from torch import Tensor

from mbrl_lib.envs._common import check_action
from mbrl_lib.envs.spec import EnvSpec

__all__ = [
    "BOUNDARY",
    "GOAL",
    "GOAL_RADIUS",
    "OBSTACLES",
    "START_HIGH",
    "START_LOW",
    "ObstaclesEnv",
    "draw_obstacles",
    "is_free",
]

#: Obstacles as ``(top-left x, top-left y, width, height)``; one covers the open rectangle
#: ``x in (tlx, tlx + w)``, ``y in (tly - h, tly)`` (y up: the top-left corner has the largest y).
OBSTACLES: tuple[tuple[float, float, float, float], ...] = (
    (-0.4, 0.8, 0.4, 0.3),
    (-0.9, 0.3, 0.2, 0.6),
    (0.6, -0.1, 0.12, 0.4),
    (-0.1, 0.2, 0.15, 0.4),
    (0.1, -0.7, 0.3, 0.15),
)
#: The point must stay in the open square ``(-BOUNDARY, BOUNDARY)^2``.
BOUNDARY: float = 0.99
GOAL: tuple[float, float] = (0.7, -0.8)
#: An episode ends once the point is closer than this to the goal.
GOAL_RADIUS: float = 0.1
START_LOW: tuple[float, float] = (-0.99, 0.26)
START_HIGH: tuple[float, float] = (0.59, 0.99)
STEP_SCALE: float = 0.1


def is_free(xy: np.ndarray) -> np.ndarray:
    """Whether points lie in the free space (inside the square, outside every obstacle).

    Args:
        xy: array of shape ``(*B, 2)``.

    Returns:
        bool array of shape ``(*B,)``. Points on an obstacle's edge count as free.
    """
    xy = np.asarray(xy, dtype=np.float64)
    if xy.shape[-1:] != (2,):
        raise ValueError(f"xy must have shape (..., 2), got {xy.shape}")
    x, y = xy[..., 0], xy[..., 1]
    free = (np.abs(x) < BOUNDARY) & (np.abs(y) < BOUNDARY)
    for tlx, tly, w, h in OBSTACLES:
        inside = (x > tlx) & (x < tlx + w) & (y > tly - h) & (y < tly)
        free &= ~inside
    return free


def draw_obstacles(
    ax: Any,
    *,
    goal: tuple[float, float] = GOAL,
    show_start: bool = True,
    obstacle_color: str = "0.35",
) -> Any:
    """Draw the map (square, obstacles, goal region, start region) on a matplotlib Axes.

    matplotlib is imported only here. Returns ``ax`` (equal aspect, limits ``[-1, 1]``).
    """
    from matplotlib.patches import Circle, Rectangle

    ax.add_patch(
        Rectangle((-BOUNDARY, -BOUNDARY), 2 * BOUNDARY, 2 * BOUNDARY, fill=False, lw=1.5, ec="k")
    )
    for i, (tlx, tly, w, h) in enumerate(OBSTACLES):
        # matplotlib anchors a Rectangle at its lower-left corner: (tlx, tly - h)
        ax.add_patch(
            Rectangle(
                (tlx, tly - h), w, h, color=obstacle_color, label="obstacle" if i == 0 else None
            )
        )
    if show_start:
        ax.add_patch(
            Rectangle(
                START_LOW,
                START_HIGH[0] - START_LOW[0],
                START_HIGH[1] - START_LOW[1],
                fill=False,
                ls="--",
                ec="tab:blue",
                label="start region",
            )
        )
    ax.add_patch(Circle(goal, GOAL_RADIUS, color="tab:green", alpha=0.4, label="goal"))
    ax.plot(*goal, marker="*", color="tab:green", ms=10)
    ax.set_xlim(-1.0, 1.0)
    ax.set_ylim(-1.0, 1.0)
    ax.set_aspect("equal")
    return ax


class ObstaclesEnv(gym.Env):
    """2-D point navigation around five rectangular obstacles (see the module docstring).

    Observation: ``(x, y, goal_x, goal_y)``, float32, shape ``(4,)``.
    Action: ``Box(-1, 1, (2,))``; out-of-range actions are clipped; a wrong shape raises
    ValueError, NaN / inf raises ValueError.
    ``info``: ``distance`` (to the goal after the move) and ``refused`` (the move was refused).

    Args:
        render_mode: ``None`` or ``"rgb_array"`` (a matplotlib drawing of the map, the goal and
            the path so far, as a ``(size, size, 3)`` uint8 array).
        render_size: side of the rendered frame in pixels.
    """

    metadata = {"render_modes": ["rgb_array"], "render_fps": 10}

    def __init__(self, render_mode: str | None = None, render_size: int = 400) -> None:
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(
                f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}"
            )
        self.render_mode = render_mode
        self.render_size = int(render_size)
        self.goal = np.asarray(GOAL, dtype=np.float32)
        self.observation_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)
        self._pos = np.zeros(2, dtype=np.float32)
        self._path: list[np.ndarray] = []
        self._figure: Any = None

    def _obs(self) -> np.ndarray:
        return np.concatenate([self._pos, self.goal]).astype(np.float32)

    def _distance(self) -> float:
        return float(np.linalg.norm(self._pos.astype(np.float64) - self.goal.astype(np.float64)))

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        """Start a new episode at a random valid point of the start region.

        Args:
            seed: seeds the environment's random generator (same seed, same actions: same
                episode).
            options: ``{"position": (x, y)}`` starts at that free point instead (for
                experiments and tests).

        Returns ``(obs, info)``; ``obs`` has shape ``(4,)``.
        """
        super().reset(seed=seed)
        if options is not None and options.get("position") is not None:
            pos = np.asarray(options["position"], dtype=np.float32)
            if pos.shape != (2,) or not bool(is_free(pos)):
                raise ValueError(
                    f"options['position'] must be a free (x, y) point inside (-0.99, 0.99)^2 and "
                    f"outside the obstacles, got {options['position']!r}"
                )
        else:
            for _ in range(1000):
                pos = self.np_random.uniform(START_LOW, START_HIGH).astype(np.float32)
                if is_free(pos):
                    break
            else:  # pragma: no cover - the start region is almost entirely free
                raise RuntimeError("could not sample a valid start position")
        self._pos = pos
        self._path = [pos.copy()]
        return self._obs(), {"distance": self._distance()}

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        """Move by ``clip(action, -1, 1) / 10`` unless the end point is blocked.

        Args:
            action: shape ``(2,)``.

        Returns:
            ``(obs (4,), reward, terminated, truncated=False, info)``.
        """
        act = check_action(action, self.action_space)
        proposal = (self._pos + STEP_SCALE * act).astype(np.float32)
        refused = not bool(is_free(proposal))
        if not refused:
            self._pos = proposal
        self._path.append(self._pos.copy())
        distance = self._distance()
        info = {"distance": distance, "refused": refused}
        # reward: minus the distance from the NEW position to the goal
        return self._obs(), -distance, distance < GOAL_RADIUS, False, info

    def render(self) -> np.ndarray | None:
        """Return the map with the path so far as a ``(size, size, 3)`` uint8 array."""
        if self.render_mode is None:
            gym.logger.warn(
                "render() called without a render_mode; pass render_mode='rgb_array' to gym.make"
            )
            return None
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure

        if self._figure is None:
            dpi = 100
            fig = Figure(figsize=(self.render_size / dpi, self.render_size / dpi), dpi=dpi)
            FigureCanvasAgg(fig)
            ax = fig.add_axes((0.0, 0.0, 1.0, 1.0))
            draw_obstacles(ax, goal=(float(self.goal[0]), float(self.goal[1])))
            ax.set_axis_off()
            (line,) = ax.plot([], [], "-", color="tab:orange", lw=1.5)
            (point,) = ax.plot([], [], "o", color="tab:red", ms=6)
            self._figure = (fig, line, point)
        fig, line, point = self._figure
        path = np.asarray(self._path if self._path else [self._pos])
        line.set_data(path[:, 0], path[:, 1])
        point.set_data([self._pos[0]], [self._pos[1]])
        fig.canvas.draw()
        frame = np.asarray(fig.canvas.buffer_rgba())[..., :3]
        return np.ascontiguousarray(frame)

    def close(self) -> None:
        self._figure = None


# ----------------------------------------------------------------- the task, for planning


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


SPEC = EnvSpec(
    "mbrl_lib/Obstacles-v0", _obstacles_reward, (4,), 2, 100, terminated=_obstacles_terminated,
    entry_point="mbrl_lib.envs.obstacles:ObstaclesEnv", code=("mbrl_lib/envs/obstacles.py",),
    # revision 2: starts in the assignment's region x in [-0.99, 0.59], y in [0.26, 0.99]
    # (revision 1: a corner of it, x in [-0.95, -0.5], y in [0.5, 0.95])
    revision=2,
)
