"""Does every trick of the fast inference path still pay? Each one against the path without it.

Run: ``.venv/bin/python benchmarks/bench_inference.py [--threads T] [--rounds R]`` (``make
bench``). About two minutes at the defaults (one of them compiling and tuning the
``max-autotune`` variant when inductor's cache is cold). At the cheetah model size (3 members of
27-250-250-21, ReLU), 1,000 rows per member (one planning step of one episode) and 10,000
(ten episodes planned in one call), it times, interleaved in one process:

* ``reference``: :func:`~mbrl_lib.models.inference.reference_next_states`, the plain formula;
* ``fused [bmm]`` and ``fused [onednn]``: :class:`~mbrl_lib.models.inference.FusedInference`
  with each of its two CPU kernel choices, every trick on (the one
  :func:`~mbrl_lib.hardware.cpu_gemm_backend` picks on this CPU is marked ``default``);
* ``fused [K] without X``: the same with one trick taken out (bmm: folded bias and padding,
  padding alone, reused buffers, row chunks, row blocks for the thread load; oneDNN: packed
  weights, row chunks);
* the mainstream alternatives, so that a hand-written trick has to beat them on this CPU:
  ``torch.compile`` of the reference (inductor's generated C++), ``torch.compile`` in
  ``max-autotune`` mode with inductor's freezing (pre-packed weights, its C++ GEMM template with
  bias and ReLU fused, chosen per layer against MKL and oneDNN), and the int8 path (fbgemm);
* the machine's own fp32 GEMM rate (4096x256 @ 256x256), the limit the fused path is held to:
  the fastest of ``torch.mm`` (MKL) and oneDNN's linear on the plain and on the packed weight
  (as the fast path multiplies), because MKL runs AVX2 code on AMD CPUs with AVX-512, where
  oneDNN's rate is the machine's, and packing pays there (quiet AVX-512 EPYC, 2 threads: 553
  GFLOP/s packed against about 430 plain).

It prints medians, GFLOP/s, the share of the GEMM limit and, per trick, whether it measured
faster here. bfloat16 is timed only where the CPU has native bf16 matmuls (AMX or
AVX512-BF16); elsewhere it is skipped with the reason (it runs up to 100x slower there).
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from collections.abc import Callable
from contextlib import ExitStack
from unittest import mock

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from bench_models import interleaved, mlp_flops  # noqa: E402

import mbrl_lib.models.inference as inference  # noqa: E402
from mbrl_lib.hardware import (  # noqa: E402
    cpu_features,
    cpu_gemm_backend,
    cpu_model,
    keep_freed_memory,
    native_bf16_matmul,
)
from mbrl_lib.models import DynamicsModel  # noqa: E402
from mbrl_lib.models.inference import FusedInference, reference_next_states  # noqa: E402

OBS, ACT, HIDDEN, E = 21, 6, 250, 3
GAIN = 1.03          # a trick "pays" when the path without it is at least 3% slower


class _Without(FusedInference):
    """FusedInference with some tricks taken out, for timing only (results stay equal)."""

    def __init__(self, model: DynamicsModel, backend: str, *, pad: bool = True, buffers: bool = True,
                 blocks: bool = True, chunks: bool = True, packed: bool = True):
        super().__init__(model.ensemble, model.normalizer)
        self.backend = backend
        self.pad, self.buffers, self.blocks, self.packed = pad, buffers, blocks, packed
        self.chunk_rows = None if chunks else 0

    def weights(self):
        with ExitStack() as stack:
            if not self.pad:
                stack.enter_context(mock.patch.object(inference, "_pad16", lambda n: n))
            if not self.packed:
                stack.enter_context(mock.patch.object(inference, "_onednn_pack", lambda w: w))
            return super().weights()

    def _buffer(self, slot, shape, dtype, device):
        if self.buffers:
            return super()._buffer(slot, shape, dtype, device)
        return torch.empty(shape, dtype=dtype, device=device)

    def __call__(self, obs, act, noise=None):
        with ExitStack() as stack:
            if not self.blocks:
                stack.enter_context(mock.patch.object(inference, "split_factor", lambda *a: 1))
            return super().__call__(obs, act, noise)


def unfolded_forward(model: DynamicsModel) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """The fused path without the folded bias and padding: one baddbmm per layer (bias added
    by the matmul), in-place activations, the same explicit (un)normalization."""
    net, nz = model.ensemble, model.normalizer

    @torch.no_grad()
    def forward(obs, act):
        x = torch.cat([nz.normalize_obs(obs), nz.normalize_act(act)], -1)
        for i, layer in enumerate(net.layers):
            x = torch.baddbmm(layer.bias, x, layer.weight)
            if i < len(net.layers) - 1:
                x.relu_()
        return obs + nz.unnormalize_delta(x[..., :OBS])
    return forward


def _call(fn: Callable[[torch.Tensor, torch.Tensor], object], obs: torch.Tensor,
          act: torch.Tensor) -> Callable[[], object]:
    return lambda: fn(obs, act)


class _LinearMembers(torch.nn.Module):
    """The reference as a module: per member a stack of ``nn.Linear`` + ReLU (weights as
    parameters, so that inductor's freezing can fold and pre-pack them as constants)."""

    def __init__(self, model: DynamicsModel):
        super().__init__()
        net, self.nz = model.ensemble, model.normalizer
        self.members = torch.nn.ModuleList()
        for m in range(net.ensemble_size):
            layers: list[torch.nn.Module] = []
            for i, lay in enumerate(net.layers):
                lin = torch.nn.Linear(lay.weight.shape[1], lay.weight.shape[2])
                with torch.no_grad():
                    lin.weight.copy_(lay.weight[m].t())
                    lin.bias.copy_(lay.bias[m, 0])
                layers.append(lin)
                if i < len(net.layers) - 1:
                    layers.append(torch.nn.ReLU())
            self.members.append(torch.nn.Sequential(*layers))

    def forward(self, obs: torch.Tensor, act: torch.Tensor) -> torch.Tensor:
        x = torch.cat([self.nz.normalize_obs(obs), self.nz.normalize_act(act)], -1)
        out = torch.stack([member(x[m]) for m, member in enumerate(self.members)])
        return obs + self.nz.unnormalize_delta(out[..., :OBS])


def autotuned_forward(model: DynamicsModel) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """``torch.compile(mode="max-autotune")`` with inductor's freezing, per-member ``nn.Linear``:
    inductor's CPU recipe for inference (weights pre-packed as constants, bias and ReLU fused
    into its C++ GEMM template where that template times faster than MKL, per layer shape)."""
    import logging

    import torch._inductor.config as inductor_config

    logging.getLogger("torch._inductor.select_algorithm").setLevel(logging.ERROR)  # its tuning tables
    module = _LinearMembers(model).eval()
    with inductor_config.patch(freezing=True, max_autotune_report_choices_stats=False):
        compiled = torch.compile(module, mode="max-autotune")
        with torch.no_grad():
            for rows in (1000, 10000):   # compile and tune both shapes here, not inside the timing
                compiled(torch.randn(E, rows, OBS), torch.randn(E, rows, ACT))
    return torch.no_grad()(compiled)


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--rounds", type=int, default=20)
    args = p.parse_args(argv)
    torch.set_num_threads(args.threads)
    flags = " ".join(cpu_features()) or "no AVX2/AVX-512/AMX flags"
    load = os.getloadavg()
    print(f"CPU: {cpu_model()} ({os.cpu_count()} logical cores; {flags})")
    print(f"torch {torch.__version__}, {args.threads} threads, "
          f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset')}, load average {load[0]:.2f}")
    # as planning does where it runs the oneDNN kernels: without it their fresh multi-MB outputs
    # are page-faulted in at every call and the 10,000-row forwards measure malloc, not the
    # kernels (24 against 9.6 ms on the AVX-512 EPYC; benchmarks/bench_allocator.py)
    kept = keep_freed_memory() if cpu_gemm_backend() == "onednn" else False
    print(f"freed memory kept in the process (hardware.keep_freed_memory): {'yes' if kept else 'no'}")

    rng = np.random.default_rng(0)
    obs_d = rng.normal(size=(5000, OBS)).astype(np.float32)
    act_d = rng.uniform(-1, 1, size=(5000, ACT)).astype(np.float32)
    model = DynamicsModel(OBS, ACT, E, (HIDDEN, HIDDEN), seed=0)
    model.update_normalizer(obs_d, act_d, obs_d + 0.1 * rng.normal(size=obs_d.shape).astype(np.float32))

    dtypes = [torch.float32]
    if native_bf16_matmul():
        dtypes.append(torch.bfloat16)
    else:
        print("bfloat16: skipped, this CPU has neither AMX nor AVX512-BF16 (bf16 matmuls run up to "
              "100x slower than fp32 here; the int16 ReLU trick is bf16-only and not timed)")

    a, b, c = torch.randn(4096, 256), torch.randn(256, 256), torch.empty(4096, 256)
    default = cpu_gemm_backend()
    backends = ["bmm", *(["onednn"] if torch.backends.mkldnn.is_available() else [])]
    bt, zero = b.t().contiguous(), torch.zeros(256)
    bt_packed = torch.ops.mkldnn._reorder_linear_weight(bt, 4096) if "onednn" in backends else None
    print(f"fast-path kernels on this CPU (hardware.cpu_gemm_backend): {default}")
    t0 = time.perf_counter()
    compiled = torch.compile(lambda o, u: reference_next_states(model.ensemble, model.normalizer, o, u))
    compiled(torch.randn(E, 8, OBS), torch.randn(E, 8, ACT))
    print(f"torch.compile of the reference: {time.perf_counter() - t0:.0f} s to compile")
    t0 = time.perf_counter()
    autotuned = autotuned_forward(model)
    print(f"torch.compile(max-autotune, freezing) of per-member nn.Linear: {time.perf_counter() - t0:.0f} s "
          "to compile and tune")
    gemm_flops = 2 * 4096 * 256 * 256
    ok = True
    for rows in (1000, 10000):
        obs, act = torch.randn(E, rows, OBS), torch.randn(E, rows, ACT)
        flops = mlp_flops(E, rows, (OBS + ACT, HIDDEN, HIDDEN, OBS))
        inner = 5 if rows == 1000 else 1
        for dt in dtypes:
            tag = "" if dt == torch.float32 else " bf16"
            engines = {}
            for be in backends:
                engines[f"fused [{be}]"] = _Without(model, be)
                if be == "bmm":
                    engines["fused [bmm] without padding"] = _Without(model, be, pad=False)
                else:
                    engines["fused [onednn] without packed weights"] = _Without(model, be, packed=False)
                if be == "bmm":          # the oneDNN path allocates (reused buffers measured no gain there)
                    engines["fused [bmm] without reused buffers"] = _Without(model, be, buffers=False)
                engines[f"fused [{be}] without row chunks"] = _Without(model, be, chunks=False)
                if be == "bmm" and torch.get_num_threads() > 1:
                    engines["fused [bmm] without row blocks"] = _Without(model, be, blocks=False)
                elif be == "bmm" and rows == 1000 and dt == torch.float32:
                    # row blocks only balance the threads: at one thread the split factor is 1 anyway
                    print("row blocks: not timed, they only matter with more than one thread")
            for eng in engines.values():
                eng.set_dtype(dt)
                torch.testing.assert_close(eng(obs, act), reference_next_states(model.ensemble, model.normalizer, obs, act),
                                           atol=1e-5 if dt == torch.float32 else 5e-2,
                                           rtol=1e-5 if dt == torch.float32 else 5e-2)
            variants: dict[str, tuple[Callable[[], object], int]] = {
                f"{k}{tag}": (_call(eng, obs, act), inner) for k, eng in engines.items()}
            if dt == torch.float32:
                variants["fused [bmm] without folded bias and padding"] = (_call(unfolded_forward(model), obs, act), inner)
                variants["reference"] = (_call(lambda o, u: reference_next_states(model.ensemble, model.normalizer, o, u),
                                               obs, act), inner)
                variants["alternative: torch.compile(reference)"] = (_call(compiled, obs, act), inner)
                torch.testing.assert_close(autotuned(obs, act), reference_next_states(model.ensemble, model.normalizer, obs, act),
                                           atol=1e-5, rtol=1e-5)
                variants["alternative: compile(max-autotune, freezing)"] = (_call(autotuned, obs, act), inner)
                int8 = FusedInference(model.ensemble, model.normalizer)
                int8.set_dtype(torch.qint8)
                variants["alternative: int8 (fbgemm, approximate)"] = (_call(int8, obs, act), inner)
                variants["GEMM 4096x256x256 torch.mm"] = ((lambda: torch.mm(a, b, out=c)), 10)
                if "onednn" in backends:
                    variants["GEMM 4096x256x256 oneDNN"] = (
                        (lambda: torch.ops.mkldnn._linear_pointwise(a, bt, zero, "none", [], "")), 10)
                    # and on the weight packed ahead, as the fast path multiplies: the best rate
                    variants["GEMM 4096x256x256 oneDNN packed"] = (
                        (lambda: torch.ops.mkldnn._linear_pointwise(a, bt_packed, zero, "none", [], "")), 10)
            med, _ = interleaved(variants, rounds=args.rounds)
            gemms = {k[len("GEMM 4096x256x256 "):]: gemm_flops / t / 1e9 for k, t in med.items() if k.startswith("GEMM")}
            gemm = max(gemms.values()) if gemms else None
            print(f"\n{E} members x {rows} rows{tag} ({flops / 1e9:.2f} GFLOP per call; medians of {args.rounds} rounds)")
            if gemm:
                print(f"  machine fp32 GEMM limit: {gemm:.1f} GFLOP/s (the fastest of "
                      + ", ".join(f"{k} {v:.1f}" for k, v in gemms.items()) + ")")
            for name, t in med.items():
                if name.startswith("GEMM"):
                    continue
                rate = flops / t / 1e9
                share = f"{100 * rate / gemm:5.1f}% of GEMM" if gemm else ""
                mark = "  (default here)" if name == f"fused [{default}]{tag}" else ""
                print(f"  {name:42s} {1e3 * t:8.2f} ms  {rate:6.1f} GFLOP/s  {share}{mark}")
            fused = med[f"fused [{default}]{tag}"]
            for name, t in med.items():
                if " without " in name and name.startswith("fused ["):
                    base = med[name.split(" without ")[0] + tag]
                    verdict = "pays" if t >= GAIN * base else "no gain measured here"
                    print(f"  {name[len('fused '):]:42s} x{t / base:5.2f} without it: {verdict}")
            if len(backends) > 1:
                other = next(be for be in backends if be != default)
                t_other = med[f"fused [{other}]{tag}"]
                verdict = "the default is right here" if t_other >= fused else "the other kernels are FASTER here"
                print(f"  kernels: [{other}] x{t_other / fused:5.2f} the default [{default}]'s time: {verdict}")
            if "reference" in med:
                print(f"  fused [{default}] against reference: x{med['reference'] / fused:.2f}")
                ok &= med["reference"] >= fused
            for name, t in med.items():
                if name.startswith("alternative"):
                    verdict = "faster than fused" if t * GAIN <= fused else "not faster than fused"
                    print(f"  {name[len('alternative: '):]:42s} x{t / fused:5.2f} the fused [{default}] time: {verdict}")
    print("\nfused no slower than the reference at every size:", "met" if ok else "MISSED")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
