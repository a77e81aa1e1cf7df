"""Pieces both loops share: seeding, devices, environments, evaluation and the iteration record."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import gymnasium as gym
import numpy as np
import torch

from mbrl_lib.data import collect_episodes, make_vector_env
from mbrl_lib.experiments import clock
from mbrl_lib.experiments.config import ConfigError, ExperimentConfig

# Purposes of the per-iteration random streams: each (seed, iteration, purpose) gets its own,
# so a resumed run draws exactly what an uninterrupted one would.
STREAMS = {"collect": 0, "eval": 1, "model": 2, "planner": 3, "agent": 4, "init": 5}


def stream_seed(seed: int, iteration: int, purpose: str) -> int:
    """A 31-bit seed for one purpose in one iteration, derived from the run's seed."""
    ss = np.random.SeedSequence([seed, iteration, STREAMS[purpose]])
    return int(ss.generate_state(1)[0] & 0x7FFFFFFF)


def torch_generator(seed: int, device: torch.device) -> torch.Generator:
    gen = torch.Generator(device=device)
    gen.manual_seed(seed)
    return gen


def resolve_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device={name!r} was asked for but torch sees no CUDA device; use device=cpu")
    return device


def make_env(cfg: ExperimentConfig, num_envs: int) -> gym.vector.VectorEnv:
    kwargs = {"max_episode_steps": cfg.ep_len} if cfg.ep_len is not None else {}
    return make_vector_env(cfg.env_id, num_envs=num_envs, **kwargs)


def check_env_id(env_id: str) -> None:
    """Fail before any work if the id is unknown to gymnasium or has no batched reward."""
    from mbrl_lib.envs import get_task

    if env_id not in gym.registry:
        known = sorted(k for k in gym.registry if k.startswith("mbrl_lib/"))
        raise ConfigError(f"env_id {env_id!r} is not a registered gymnasium id; ours are {known}")
    try:
        get_task(env_id)  # raises with the list of ids that have batched reward functions
    except ValueError as err:
        raise ConfigError(str(err)) from None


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


class Stopwatch:
    """Seconds since it was made, plus ``already``; time the process spent stopped (SIGSTOP)
    is left out (:mod:`mbrl_lib.experiments.clock`)."""

    def __init__(self, already: float = 0.0) -> None:
        self.already = already
        self.start = clock.now()

    @property
    def total(self) -> float:
        return self.already + clock.now() - self.start


def metrics_row(**values: Any) -> dict[str, Any]:
    return {k: (float(v) if isinstance(v, (np.floating, np.integer)) else v) for k, v in values.items()}
