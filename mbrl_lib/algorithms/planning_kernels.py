"""Which kernels and dtype a run plans with, chosen once by timing the planner's own call.

The fastest way to multiply depends on the model's shape (members, width, depth, activation,
rows per member) and on the CPU, not on the vendor alone (issue 51: on one AVX2 EPYC oneDNN is
right for the cheetah's 3 x (2 x 250) ReLU model and 1.23x slower than ``bmm`` for a PETS-size
5 x (4 x 200) SiLU Gaussian ensemble). So with ``planning_kernels: auto`` a run times, when its
model is first built, one full planning decision of its own planner -- the real candidates,
horizon, propagation and particles, at the real number of episodes per call -- with every
candidate path, and keeps the fastest:

* ``reference``: the plain float32 path (:func:`mbrl_lib.models.inference.reference_next_states`,
  one matmul per layer), so that the choice is never slower than it;
* ``bmm`` and ``onednn``: the fused float32 paths (:class:`~mbrl_lib.models.inference.FusedInference`);
* ``int8`` (CPU) and ``bfloat16`` (only where bf16 matmuls are native), when ``planning_dtype``
  is ``auto``.

``MBRL_CPU_GEMM`` fixes the float32 kernels and ``planning_dtype`` (other than ``auto``) the
dtype; what is fixed is not timed. With ``planning_kernels: rule`` (the default, which keeps the
numerics of the campaigns started before this module) the float32 kernels follow
:func:`mbrl_lib.hardware.cpu_gemm_backend`, and only an ``auto`` dtype is timed.

The choice is recorded in ``run_info.json`` (``planning.kernels``) with its timings and CPU,
and a resumed run keeps it (also on another CPU, where it says ``inherited``), so that a seed
plans with the same kernels from its first iteration to its last.
"""

from __future__ import annotations

import math
import os
import statistics
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
import torch

from mbrl_lib.hardware import (
    CPU_GEMM_ENV,
    cpu_family_model,
    cpu_gemm_backend,
    cpu_model,
    native_bf16_matmul,
)

DTYPES = {"float32": torch.float32, "bfloat16": torch.bfloat16, "int8": torch.qint8}
FLOAT32_PATHS = ("reference", "bmm", "onednn")
"""The float32 candidates: the plain reference path and the two fused kernels."""


@dataclass
class KernelChoice:
    """What a run plans with, and how that was decided.

    Attributes:
        backend: the float32 path, one of :data:`FLOAT32_PATHS` (what the model's
            ``inference_backend`` is set to; int8 and bf16 use their own kernels).
        dtype: the planning dtype, a key of :data:`DTYPES`.
        how: ``timed`` (the planner's call was timed here), ``rule`` (nothing left to time),
            or ``inherited`` (a resumed run keeps the choice its first segment made).
        timings_ms: median milliseconds per planning call of every timed candidate, by name
            (``reference``, ``bmm``, ``onednn``, ``int8``, ``bfloat16``), at ``episodes``.
        episodes: episodes planned per timed call (the run's parallel environments).
        cpu: the CPU the choice was made on (model name and family/model).
        fixed: what the environment or the config fixed (not timed), e.g. ``MBRL_CPU_GEMM=bmm``.
    """

    backend: str
    dtype: str
    how: str
    timings_ms: dict[str, float] = field(default_factory=dict)
    episodes: int = 0
    cpu: str = ""
    fixed: list[str] = field(default_factory=list)

    @property
    def name(self) -> str:
        """The chosen candidate's name (``bmm``, ``onednn``, ``reference``, ``int8``, ``bfloat16``)."""
        return candidate_name(self.backend, self.dtype)

    def to_dict(self) -> dict[str, Any]:
        return {**asdict(self), "chosen": self.name}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> KernelChoice:
        return cls(backend=d["backend"], dtype=d["dtype"], how=d["how"],
                   timings_ms=dict(d.get("timings_ms", {})), episodes=int(d.get("episodes", 0)),
                   cpu=d.get("cpu", ""), fixed=list(d.get("fixed", [])))


def this_cpu() -> str:
    """The CPU as a choice records it: model name and family/model."""
    return f"{cpu_model()} (family/model {cpu_family_model()})"


def candidates(planning_kernels: str, planning_dtype: str, device: torch.device) -> tuple[list[tuple[str, str]], list[str]]:
    """The (backend, dtype) pairs to time, and what is fixed (for the record).

    Float32 paths: all of :data:`FLOAT32_PATHS` under ``auto`` (oneDNN where torch has it),
    the one ``MBRL_CPU_GEMM`` names if set, else the rule's. Other dtypes: ``planning_dtype``
    if it is not ``auto``, else int8 (CPU) and bf16 (where native) besides float32.
    """
    fixed = []
    forced = os.environ.get(CPU_GEMM_ENV, "").strip().lower()
    rule = cpu_gemm_backend()          # raises on a bad MBRL_CPU_GEMM
    if forced:
        backends = [forced]
        fixed.append(f"{CPU_GEMM_ENV}={forced}")
    elif planning_kernels == "auto" and device.type == "cpu":
        backends = [b for b in FLOAT32_PATHS if b != "onednn" or torch.backends.mkldnn.is_available()]
    else:
        backends = [rule]
        fixed.append(f"float32 kernels by rule: {rule}")
    if planning_dtype != "auto":
        dtypes = [planning_dtype]
        fixed.append(f"planning_dtype={planning_dtype}")
    else:
        dtypes = ["float32", *(["int8"] if device.type == "cpu" else []),
                  *(["bfloat16"] if native_bf16_matmul(device.type) else [])]
    pairs = [(b, "float32") for b in backends] if "float32" in dtypes else []
    # other dtypes use their own kernels; the backend recorded with them is the float32 one
    pairs += [(forced or rule, d) for d in dtypes if d != "float32"]
    return pairs, fixed


def candidate_name(backend: str, dtype: str) -> str:
    """A candidate's name: its float32 path, or its dtype (int8 and bf16 have their own kernels)."""
    return backend if dtype == "float32" else dtype


def time_planning_calls(model, make_policy: Callable[[torch.dtype], Any], pairs: list[tuple[str, str]],
                        obs: np.ndarray, rounds: int = 3) -> dict[str, float]:
    """Median milliseconds of one planning call ``policy(obs)`` for each (backend, dtype) pair.

    ``make_policy(dtype)`` builds the run's planner and MPC policy for that planning dtype; the
    model's float32 path is set to ``backend`` around each call. Every candidate is warmed up
    once (its weights are prepared then), then the candidates are timed ``rounds`` times,
    interleaved, in an order that rotates each round. The model's backend and dtype are
    restored afterwards, and the policies' own random streams are theirs alone.
    """
    before_backend, before_dtype = model.inference_backend, model.inference_dtype
    policies = {}
    times: dict[tuple[str, str], list[float]] = {p: [] for p in pairs}
    try:
        for backend, dtype in pairs:
            model.inference_backend = backend
            policies[backend, dtype] = make_policy(DTYPES[dtype])
            policies[backend, dtype](obs)
        for r in range(rounds):
            for pair in pairs[r % len(pairs):] + pairs[:r % len(pairs)]:
                model.inference_backend = pair[0]
                t0 = time.perf_counter()
                policies[pair](obs)
                times[pair].append(time.perf_counter() - t0)
    finally:
        model.inference_backend = before_backend
        model.set_inference_dtype(before_dtype)
    return {candidate_name(*p): round(1e3 * statistics.median(v), 3) for p, v in times.items()}


def choose_kernels(model, make_policy: Callable[[torch.dtype], Any], pairs: list[tuple[str, str]],
                   fixed: list[str], shapes: list[tuple[np.ndarray, float]], rounds: int = 3) -> KernelChoice:
    """The fastest of the candidate ``pairs`` (from :func:`candidates`, at least two) for the
    run's planning calls (see the module docstring).

    Args:
        model: the run's dynamics model (its weights need not be trained: the cost of a call
            depends on shapes, not on values).
        make_policy: builds the run's MPC policy for a planning dtype.
        pairs, fixed: what :func:`candidates` returned.
        shapes: (start states (P, obs_dim), calls per iteration at that P) for each distinct
            number of episodes the run plans at once; the candidate with the least summed time
            per iteration wins.
    """
    total: dict[str, float] = {}
    first: dict[str, float] = {}
    for i, (obs, calls) in enumerate(shapes):
        ms = time_planning_calls(model, make_policy, pairs, obs, rounds)
        if i == 0:
            first = ms
        for name, t in ms.items():
            total[name] = total.get(name, 0.0) + calls * t
    best = min(pairs, key=lambda p: total[candidate_name(*p)])
    return KernelChoice(best[0], best[1], "timed", timings_ms=first, episodes=int(shapes[0][0].shape[0]),
                        cpu=this_cpu(), fixed=fixed)


def inherit(recorded: dict[str, Any]) -> KernelChoice:
    """The choice a resumed run keeps: the recorded one, marked ``inherited`` (not timed again;
    ``cpu`` still names the CPU it was made on, which may differ from this one)."""
    choice = KernelChoice.from_dict(recorded)
    choice.how = "inherited"
    return choice


def calls_per_iteration(num_steps: int, parallel: int) -> float:
    """Planning calls that collecting ``num_steps`` steps with ``parallel`` environments makes."""
    return float(math.ceil(max(num_steps, 0) / max(parallel, 1)))


__all__ = ["DTYPES", "FLOAT32_PATHS", "KernelChoice", "calls_per_iteration", "candidates", "choose_kernels",
           "inherit", "this_cpu", "time_planning_calls"]
