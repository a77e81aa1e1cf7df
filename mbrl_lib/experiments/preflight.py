"""The checks a run makes before any work: a known task, an available device, a planning dtype
this machine runs fast. Each failure is a :class:`ConfigError` that names the problem and what
to do; ``mbrl reproduce`` skips a run with the same words."""

from __future__ import annotations

import gymnasium as gym
import torch

from mbrl_lib.configs import ConfigError, ExperimentConfig


def resolve_device(name: str) -> torch.device:
    """The torch device of a config's ``device`` (``auto``: CUDA where torch sees one)."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(name)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ConfigError(f"device={name!r} was asked for but torch sees no CUDA device; use device=cpu")
    return device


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


def bf16_refusal(cfg: ExperimentConfig, device_type: str) -> str | None:
    """Why a run of ``cfg`` on ``device_type`` is refused (bf16 planning where bf16 matmuls are
    emulated, not forced), or None. ``run_experiment`` raises it; ``mbrl reproduce`` skips with it."""
    from mbrl_lib.hardware import cpu_features, native_bf16_matmul

    if cfg.algorithm != "mpc" or cfg.planning_dtype != "bfloat16" or cfg.allow_slow_bfloat16:
        return None
    if native_bf16_matmul(device_type):
        return None
    return ("planning_dtype=bfloat16 needs a CPU with AMX or AVX512-BF16 to be fast; this one has "
            f"{' '.join(cpu_features()) or 'neither'}, so bf16 matmuls would be emulated and planning "
            "would run many times slower than in float32 (the returns stay valid). Use "
            "--set planning_dtype=float32, or force it with --set allow_slow_bfloat16=true")


def check_planning_dtype(cfg: ExperimentConfig, device: torch.device) -> None:
    """Refuse bfloat16 planning where bf16 matmuls are emulated, unless it is forced, and
    int8 planning off CPU."""
    if (why := bf16_refusal(cfg, device.type)) is not None:
        raise ConfigError(why)
    if cfg.algorithm == "mpc" and cfg.planning_dtype == "int8" and device.type != "cpu":
        raise ConfigError(f"planning_dtype=int8 runs on CPU only (fbgemm), this run is on {device.type}; "
                          "use --set planning_dtype=float32 or bfloat16")


__all__ = ["bf16_refusal", "check_env_id", "check_planning_dtype", "resolve_device"]
