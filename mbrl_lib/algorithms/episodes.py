"""Episodes an algorithm runs in its environment: the vector env of a run, evaluation on fresh
episodes, and the metrics row an iteration returns."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np

from mbrl_lib import clock
from mbrl_lib.algorithms.seeding import stream_seed
from mbrl_lib.configs import ExperimentConfig
from mbrl_lib.data import collect_episodes, make_vector_env


def make_env(cfg: ExperimentConfig, num_envs: int) -> gym.vector.VectorEnv:
    kwargs = {"max_episode_steps": cfg.ep_len} if cfg.ep_len is not None else {}
    return make_vector_env(cfg.env_id, num_envs=num_envs, **kwargs)


@dataclass
class EvalResult:
    mean: float
    std: float
    mean_len: float
    returns: np.ndarray
    seconds: float = float("nan")

    @property
    def min(self) -> float:
        return float(self.returns.min()) if len(self.returns) else float("nan")

    @property
    def max(self) -> float:
        return float(self.returns.max()) if len(self.returns) else float("nan")


def evaluate(cfg: ExperimentConfig, policy, iteration: int, progress: bool) -> EvalResult:
    """``cfg.num_eval_trajectories`` fresh episodes with ``policy``; NaN when there are none."""
    n = cfg.num_eval_trajectories
    if n == 0:
        return EvalResult(float("nan"), float("nan"), float("nan"), np.zeros(0))
    started = clock.now()
    env = make_env(cfg, min(cfg.num_envs, n))
    try:
        res = collect_episodes(
            env, policy, num_episodes=n, seed=stream_seed(cfg.seed, iteration, "eval"),
            progress=progress, desc=f"iter {iteration} eval",
        )
    finally:
        env.close()
    return EvalResult(
        float(res.episode_returns.mean()), float(res.episode_returns.std()),
        float(res.episode_lengths.mean()), res.episode_returns, clock.now() - started,
    )


def metrics_row(**values: Any) -> dict[str, Any]:
    """An iteration's metrics as plain Python numbers (numpy scalars converted)."""
    return {k: (float(v) if isinstance(v, (np.floating, np.integer)) else v) for k, v in values.items()}


__all__ = ["EvalResult", "evaluate", "make_env", "metrics_row"]
