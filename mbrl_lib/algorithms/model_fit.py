"""The dynamics model of an experiment: built from its config, refit on its buffer each iteration.

Both loops use it: MPC plans with the model, MBPO branches rollouts from it.
"""

from __future__ import annotations

import numpy as np
import torch

from mbrl_lib.algorithms.seeding import stream_seed, torch_generator
from mbrl_lib.configs import ExperimentConfig
from mbrl_lib.data import ReplayBuffer
from mbrl_lib.models import DynamicsModel


def build_model(cfg: ExperimentConfig, obs_dim: int, act_dim: int, device: torch.device) -> DynamicsModel:
    """The configured ensemble, its weights drawn from the run's ``init`` stream."""
    torch.manual_seed(stream_seed(cfg.seed, 0, "init"))
    return DynamicsModel(
        obs_dim,
        act_dim,
        ensemble_size=cfg.ensemble_size,
        hidden_sizes=(cfg.hidden_size,) * cfg.num_layers,
        activation=cfg.activation,
        gaussian=cfg.model_head == "gaussian",
        learning_rate=cfg.learning_rate,
        device=device,
    )


def fit_dynamics(cfg: ExperimentConfig, model: DynamicsModel, buffer: ReplayBuffer, iteration: int,
                 losses: list[tuple[int, int, float]]) -> float:
    """Refit the normalizer on the whole buffer, then train (warm start); returns the final loss.

    The per-step losses are appended to ``losses`` as (iteration, global step, loss). A
    non-finite loss raises :class:`mbrl_lib.errors.NumericalError` (from ``train_steps``).
    """
    data = buffer.all()
    model.update_normalizer(data["obs"], data["act"], data["next_obs"])
    result = model.train_steps(
        data,
        num_steps=cfg.num_agent_train_steps_per_iter,
        epochs=cfg.model_train_epochs,
        batch_size=cfg.train_batch_size,
        generator=torch_generator(stream_seed(cfg.seed, iteration, "model"), model.device),
        bootstrap=cfg.model_bootstrap,
        progress=cfg.progress,
    )
    step0 = len(losses)
    losses.extend((iteration, step0 + s + 1, float(v)) for s, v in enumerate(result.losses))
    return float(np.mean(result.losses[-10:])) if result.losses else float("nan")


__all__ = ["build_model", "fit_dynamics"]
