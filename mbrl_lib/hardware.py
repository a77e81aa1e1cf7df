"""What the CPU can do, for run records, benchmarks and the bf16 planning warning.

Two machines can report the same model name ("Intel(R) Xeon(R) Processor") and still differ
by a factor of five in bf16 matmul speed: only the instruction-set flags tell them apart, so
run records and benchmarks store those beside the name.

    >>> from mbrl_lib.hardware import cpu_features, native_bf16_matmul
    >>> isinstance(cpu_features(), list) and isinstance(native_bf16_matmul(), bool)
    True
"""

from __future__ import annotations

import platform
from functools import lru_cache
from pathlib import Path

MATMUL_FLAGS = ("avx2", "avx512f", "avx512_bf16", "amx_bf16", "amx_tile")
"""The /proc/cpuinfo flags that decide float32 and bfloat16 matmul speed on x86."""


@lru_cache(maxsize=1)
def _cpuinfo() -> str:
    try:
        return Path("/proc/cpuinfo").read_text()
    except OSError:
        return ""


def cpu_model() -> str:
    """The CPU's model name (``platform.processor()`` where /proc/cpuinfo is missing)."""
    for line in _cpuinfo().splitlines():
        if line.startswith("model name"):
            return line.split(":", 1)[1].strip()
    return platform.processor() or "unknown"


def cpu_features() -> list[str]:
    """The flags of :data:`MATMUL_FLAGS` this CPU has (empty where /proc/cpuinfo is missing)."""
    for line in _cpuinfo().splitlines():
        if line.startswith("flags"):
            flags = set(line.split(":", 1)[1].split())
            return [f for f in MATMUL_FLAGS if f in flags]
    return []


def native_bf16_matmul(device: str = "cpu") -> bool:
    """Whether bfloat16 matmuls run in hardware here (AMX or AVX512-BF16 on a CPU).

    Without them the CPU converts bf16 to fp32 in software and a bf16 matmul is several
    times *slower* than fp32 (measured: 18 against 82 GFLOP/s for a 4096x256 by 256x256 matmul
    on one AVX-512 core without either). CUDA devices: True (every GPU this library targets has bf16 tensor cores).
    """
    if str(device).startswith("cuda"):
        return True
    feats = cpu_features()
    return "amx_bf16" in feats or "avx512_bf16" in feats


__all__ = ["MATMUL_FLAGS", "cpu_model", "cpu_features", "native_bf16_matmul"]
