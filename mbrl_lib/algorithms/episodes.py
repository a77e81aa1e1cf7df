"""Episodes an algorithm runs in its environment: the vector env of a run, evaluation on fresh
episodes, and the metrics row an iteration returns."""

from __future__ import annotations

from dataclasses import dataclass, field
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
    trajectories: list[dict[str, np.ndarray]] = field(default_factory=list)
    """The evaluation episodes themselves (the five fields per episode), for diagnostics."""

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
        float(res.episode_lengths.mean()), res.episode_returns, clock.now() - started, res.trajectories,
    )


def model_errors_on(model, trajectories: list[dict[str, np.ndarray]], k: int, stride: int = 10) -> tuple[float, float]:
    """The dynamics model's error on real episodes it has not trained on: the 1-step and k-step
    open-loop error of its ensemble mean, following the episodes' own actions from every
    ``stride``-th state (RMS over state components in units of the normalizer's state std,
    averaged over the start states; :func:`mbrl_lib.models.evaluation.open_loop_error`). It
    draws no random numbers. NaN where no episode is long enough."""
    from mbrl_lib.models.evaluation import open_loop_error

    k = max(1, int(k))
    obs, act = [], []
    for tr in trajectories:
        states = np.concatenate([tr["obs"][:1], tr["next_obs"]])           # (T + 1, obs_dim)
        for t in range(0, len(tr["act"]) - k + 1, stride):
            obs.append(states[t:t + k + 1])
            act.append(tr["act"][t:t + k])
    if not obs:
        return float("nan"), float("nan")
    err = open_loop_error(model, np.stack(obs), np.stack(act), horizon=k)["mean_prediction_error"]
    return float(err[0]), float(err[-1])


def metrics_row(**values: Any) -> dict[str, Any]:
    """An iteration's metrics as plain Python numbers (numpy scalars converted)."""
    return {k: (float(v) if isinstance(v, (np.floating, np.integer)) else v) for k, v in values.items()}


__all__ = ["EvalResult", "evaluate", "make_env", "metrics_row", "model_errors_on"]
