"""The argument checks the planners share, each raising an error that names the argument and
what it must be, and the uniform distribution's spread that their samplers start from."""

from __future__ import annotations

import math
from typing import Any

import numpy as np
import torch
from torch import Tensor


def check_int(name: str, value: Any, minimum: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)):
        raise TypeError(f"{name} must be an int >= {minimum}, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name} must be >= {minimum}, got {value}")
    return int(value)


def check_float(name: str, value: Any, low: float, high: float = math.inf, *,
                 low_open: bool = False) -> float:
    """``value`` as a float in ``[low, high]`` (``(low, high]`` with ``low_open``), else a clear error."""
    interval = f"{'(' if low_open else '['}{low:g}, {high:g}]"
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise TypeError(f"{name} must be a float in {interval}, got {value!r}")
    value = float(value)
    if not math.isfinite(value) or value < low or value > high or (low_open and value == low):
        raise ValueError(f"{name} must be a finite float in {interval}, got {value}")
    return value


def check_elites(num_elites: Any, num_sequences: int) -> int:
    """J, the number of elites: an int in ``[1, num_sequences]``."""
    num_elites = check_int("num_elites", num_elites, 1)
    if num_elites > num_sequences:
        raise ValueError(f"num_elites must be <= num_sequences={num_sequences}, got {num_elites}")
    return num_elites


def per_action_std(name: str, value: Any, act_dim: int, *, positive: bool = False) -> Tensor:
    """A float or ``act_dim`` floats (``>= 0``, or ``> 0`` with ``positive``) as an (act_dim,) float64 tensor."""
    std = torch.as_tensor(np.asarray(value, dtype=np.float64)).reshape(-1)
    if std.numel() == 1:
        std = std.expand(act_dim).clone()
    bad = (std <= 0).any() if positive else (std < 0).any()
    if std.numel() != act_dim or not torch.isfinite(std).all() or bad:
        raise ValueError(
            f"{name} must be a float {'>' if positive else '>='} 0 or {act_dim} such values, got {value!r}")
    return std


def as_bound(name: str, value: Any) -> Tensor:
    try:
        arr = torch.as_tensor(np.asarray(value, dtype=np.float64))
    except (TypeError, ValueError) as err:
        raise TypeError(f"{name} must be a 1-D sequence of floats, got {value!r}") from err
    if arr.dim() != 1 or arr.numel() < 1:
        raise ValueError(f"{name} must be a non-empty 1-D sequence (one bound per action dim), got shape {tuple(arr.shape)}")
    if not torch.isfinite(arr).all():
        raise ValueError(f"{name} must be finite, got {arr.tolist()}")
    return arr


def uniform_std(low: Tensor, high: Tensor) -> Tensor:
    """Standard deviation of the uniform distribution on [low, high]: (high - low) / sqrt(12)."""
    return (high - low) / math.sqrt(12.0)


__all__ = ["as_bound", "check_elites", "check_float", "check_int", "per_action_std", "uniform_std"]
