"""What the CPU can do, for run records, benchmarks and the bf16 planning warning.

Two machines can report the same model name ("Intel(R) Xeon(R) Processor") and still differ
by a factor of five in bf16 matmul speed: only the instruction-set flags tell them apart, so
run records and benchmarks store those beside the name.

    >>> from mbrl_lib.hardware import cpu_features, native_bf16_matmul
    >>> isinstance(cpu_features(), list) and isinstance(native_bf16_matmul(), bool)
    True
"""

from __future__ import annotations

import os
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


def cpu_family_model() -> str:
    """The CPU's family and model numbers as ``"family/model"`` (``"23/1"``; empty where unknown).

    Virtual machines often report a bare model name (``AMD EPYC``) for CPUs that differ 9x in
    planning speed: family 23 model 1 (2.0 GHz, AVX2 on 128-bit units) and family 26 (AVX-512)
    both call themselves that on our hosts. The numbers tell them apart."""
    fields = {}
    for line in _cpuinfo().splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key in ("cpu family", "model") and key not in fields:
            fields[key] = value.strip()
        if not line.strip() and fields:                 # the first processor's block is enough
            break
    if "cpu family" not in fields or "model" not in fields:
        return ""
    return f"{fields['cpu family']}/{fields['model']}"


def cpu_vendor() -> str:
    """The CPU's vendor string (``GenuineIntel``, ``AuthenticAMD``; empty where unknown)."""
    for line in _cpuinfo().splitlines():
        if line.startswith("vendor_id"):
            return line.split(":", 1)[1].strip()
    return ""


CPU_GEMM_BACKENDS = ("bmm", "onednn")
"""The kernel choices of :func:`cpu_gemm_backend`."""

CPU_GEMM_ENV = "MBRL_CPU_GEMM"
"""Environment variable that overrides :func:`cpu_gemm_backend`: one of :data:`CPU_GEMM_BACKENDS`."""


def cpu_gemm_backend() -> str:
    """Which kernels the fast inference path multiplies with on this CPU: ``bmm`` or ``onednn``.

    ``bmm``: one ``torch.bmm`` per layer over all members, which runs on MKL for float32.
    ``onednn``: per member, oneDNN's linear with bias and activation fused and the weights
    packed ahead (``torch.ops.mkldnn._linear_pointwise``). MKL picks its kernels by CPU vendor and
    runs its AVX2 code on AMD processors even where they have AVX-512, while oneDNN picks by the
    instruction-set flags. Measured on two AMD EPYCs (``benchmarks/README.md``, quiet, one MPC
    step of the cheetah, bmm against oneDNN):

    * family 26 with AVX-512 and AVX512-BF16 (2026-12-24): a 4096x256 by 256x256 fp32 matmul at
      118 GFLOP/s in MKL and 268 in oneDNN at one thread (221 and 433 at two, 550 on a weight
      packed ahead); the 3-member cheetah forward 1.9-2.3x faster through oneDNN;
    * family 23 model 1, AVX2 only (2026-12-24, a noisy host): oneDNN 1.10-1.18x faster in three
      of the four planning cases at one thread and 1.04x slower in the fourth (random shooting,
      one episode); at two threads 1.28-1.45x faster for CEM, 1.07-1.09x slower for random
      shooting; faster summed over the four at either thread count; with oneDNN the default,
      at two threads: 1.03x, 0.99x, 1.35x, 1.45x (random shooting and CEM, 1 and 10 episodes).

    (An earlier AVX2 EPYC, 2026-12-17, had oneDNN's *unpacked* linear 1.1-1.2x slower than
    ``bmm``, measured before :func:`keep_freed_memory` existed, when oneDNN's fresh outputs were
    page-faulted in at every call: 2.5x slower at 10,000 rows on the family-26 EPYC.) So:
    ``onednn`` on AMD CPUs with AVX2, ``bmm`` everywhere else (Intel's MKL uses its AVX-512 and
    AMX kernels; not measured against oneDNN here). A fixed rule rather than a timing at
    start-up, so that the same seed plans the same actions in every run on one machine.
    ``MBRL_CPU_GEMM=bmm`` or ``=onednn`` overrides it (benchmarks time both).

    The rule was measured on the cheetah's 3-member 2 x 250 ReLU model and does not hold for
    every shape: on an AVX2 EPYC a PETS-size 5 x (4 x 200) SiLU Gaussian ensemble planned 1.23x
    faster with ``bmm`` (issue 51). A run with ``planning_kernels: auto`` therefore times its
    own planning call with each path once, when its model is built, and keeps the fastest for
    the whole run (:mod:`mbrl_lib.algorithms.planning_kernels`, ``benchmarks/bench_kernel_choice.py``);
    this rule is what ``planning_kernels: rule`` (the default for now) plans with.
    """
    forced = os.environ.get(CPU_GEMM_ENV, "").strip().lower()
    if forced:
        if forced not in CPU_GEMM_BACKENDS:
            raise ValueError(f"{CPU_GEMM_ENV} must be 'bmm' or 'onednn', got {forced!r}")
        return forced
    import torch

    if not torch.backends.mkldnn.is_available():
        return "bmm"
    return "onednn" if cpu_vendor() == "AuthenticAMD" and "avx2" in cpu_features() else "bmm"


_KEEPS_FREED_MEMORY = False


def keep_freed_memory() -> bool:
    """Make glibc's malloc keep freed memory in the process, for the planning hot path.

    oneDNN's linear (the float32 kernels on AMD CPUs) returns a fresh tensor per
    call, a few MB at planning sizes. With glibc's default thresholds, blocks of that size are
    handed back to the operating system when freed and page-faulted in again at the next call:
    on the 2-core AVX-512 EPYC (2 threads, quiet) a 3 x 10,000-row forward took 24 ms that way
    against 9.6 ms with freed memory kept, and planning had to cut its batches into blocks of
    2,048 rows to stay out of the effect. With freed memory kept (this function: ``mallopt``
    raising the mmap and trim thresholds to 1 GiB), planning hands oneDNN its batches whole
    (:meth:`mbrl_lib.models.DynamicsModel.preferred_cpu_rows_per_call`): an MPC step for ten
    episodes 10-11% faster there (``benchmarks/bench_allocator.py``), the same numbers to the
    bit. The cost: the process keeps its peak heap instead of shrinking.

    Process-wide, and so called only where it pays: when planning first asks the oneDNN kernels
    for their batch size, not at import. Returns whether it applies (False off glibc, e.g.
    macOS, where planning keeps its blocks of 2,048 rows); idempotent.
    """
    global _KEEPS_FREED_MEMORY
    if _KEEPS_FREED_MEMORY:
        return True
    if platform.system() != "Linux" or platform.libc_ver()[0] != "glibc":
        return False
    import ctypes

    try:
        libc = ctypes.CDLL("libc.so.6")
    except OSError:
        return False
    m_trim_threshold, m_mmap_threshold = -1, -3          # from glibc's malloc.h
    ok = libc.mallopt(m_mmap_threshold, 1 << 30) == 1 and libc.mallopt(m_trim_threshold, 1 << 30) == 1
    _KEEPS_FREED_MEMORY = bool(ok)
    return _KEEPS_FREED_MEMORY


def keeps_freed_memory() -> bool:
    """Whether :func:`keep_freed_memory` applies in this process."""
    return _KEEPS_FREED_MEMORY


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


__all__ = ["CPU_GEMM_BACKENDS", "CPU_GEMM_ENV", "MATMUL_FLAGS", "cpu_family_model", "cpu_gemm_backend", "cpu_model",
           "cpu_features", "cpu_vendor",
           "keep_freed_memory", "keeps_freed_memory", "native_bf16_matmul"]
