"""Does every trick of the fast inference path still pay? Each one against the path without it.

Run: ``.venv/bin/python benchmarks/bench_inference.py [--threads T] [--rounds R]`` (``make
bench``). About two minutes at the defaults (one of them compiling and tuning the
``max-autotune`` variant when inductor's cache is cold). At the cheetah model size (3 members of
27-250-250-21, ReLU), 1,000 rows per member (one planning step of one episode) and 10,000
(ten episodes planned in one call), it times, interleaved in one process:

* ``reference``: :func:`~mbrl_lib.models.inference.reference_next_states`, the plain formula;
* ``fused``: :class:`~mbrl_lib.models.inference.FusedInference`, every trick on;
* ``fused without X``: the same with one trick taken out (folded bias and padding, padding
  alone, reused buffers, row chunks, row blocks for the thread load);
* the mainstream alternatives, so that a hand-written trick has to beat them on this CPU:
  ``torch.compile`` of the reference (inductor's generated C++), ``torch.compile`` in
  ``max-autotune`` mode with inductor's freezing (pre-packed weights, its C++ GEMM template with
  bias and ReLU fused, chosen per layer against MKL), oneDNN's fused linear + ReLU
  per member (``torch.ops.mkldnn._linear_pointwise``), and the int8 path (fbgemm);
* the machine's own fp32 GEMM rate (4096x256 @ 256x256), the limit the fused path is held to.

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
from mbrl_lib.hardware import cpu_features, cpu_model, native_bf16_matmul  # noqa: E402
from mbrl_lib.models import DynamicsModel  # noqa: E402
from mbrl_lib.models.inference import FusedInference, reference_next_states  # noqa: E402

OBS, ACT, HIDDEN, E = 21, 6, 250, 3
GAIN = 1.03          # a trick "pays" when the path without it is at least 3% slower


class _Without(FusedInference):
    """FusedInference with some tricks taken out, for timing only (results stay equal)."""

    def __init__(self, model: DynamicsModel, *, pad: bool = True, buffers: bool = True,
                 blocks: bool = True, chunks: bool = True):
        super().__init__(model.ensemble, model.normalizer)
        self.pad, self.buffers, self.blocks = pad, buffers, blocks
        self.chunk_rows = None if chunks else 0

    def weights(self):
        with mock.patch.object(inference, "_pad16", inference._pad16 if self.pad else (lambda n: n)):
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


def onednn_forward(model: DynamicsModel) -> Callable[[torch.Tensor, torch.Tensor], torch.Tensor]:
    """oneDNN's fused linear + ReLU for the hidden layers, one member after another."""
    net, nz = model.ensemble, model.normalizer
    hidden = [[(lay.weight[m].t().contiguous(), lay.bias[m, 0].contiguous()) for lay in net.layers[:-1]]
              for m in range(net.ensemble_size)]
    out_w = net.layers[-1].weight.detach()[..., :OBS]
    out_b = net.layers[-1].bias.detach()[..., :OBS]

    @torch.no_grad()
    def forward(obs, act):
        x = torch.cat([nz.normalize_obs(obs), nz.normalize_act(act)], -1)
        outs = []
        for m, layers in enumerate(hidden):
            h = x[m]
            for w, b in layers:
                h = torch.ops.mkldnn._linear_pointwise(h, w, b, "relu", [], "")
            outs.append(torch.addmm(out_b[m], h, out_w[m]))
        return obs + nz.unnormalize_delta(torch.stack(outs))
    return forward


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
            engines = {
                "fused": _Without(model),
                "fused without padding": _Without(model, pad=False),
                "fused without reused buffers": _Without(model, buffers=False),
                "fused without row chunks": _Without(model, chunks=False),
            }
            if torch.get_num_threads() > 1:
                engines["fused without row blocks"] = _Without(model, blocks=False)
            elif rows == 1000 and dt == torch.float32:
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
                variants["fused without folded bias and padding"] = (_call(unfolded_forward(model), obs, act), inner)
                variants["reference"] = (_call(lambda o, u: reference_next_states(model.ensemble, model.normalizer, o, u),
                                               obs, act), inner)
                variants["alternative: torch.compile(reference)"] = (_call(compiled, obs, act), inner)
                variants["alternative: oneDNN linear+ReLU"] = (_call(onednn_forward(model), obs, act), inner)
                torch.testing.assert_close(autotuned(obs, act), reference_next_states(model.ensemble, model.normalizer, obs, act),
                                           atol=1e-5, rtol=1e-5)
                variants["alternative: compile(max-autotune, freezing)"] = (_call(autotuned, obs, act), inner)
                int8 = FusedInference(model.ensemble, model.normalizer)
                int8.set_dtype(torch.qint8)
                variants["alternative: int8 (fbgemm, approximate)"] = (_call(int8, obs, act), inner)
                variants["GEMM 4096x256x256"] = ((lambda: torch.mm(a, b, out=c)), 10)
            med, _ = interleaved(variants, rounds=args.rounds)
            gemm = gemm_flops / med["GEMM 4096x256x256"] / 1e9 if "GEMM 4096x256x256" in med else None
            print(f"\n{E} members x {rows} rows{tag} ({flops / 1e9:.2f} GFLOP per call; medians of {args.rounds} rounds)")
            if gemm:
                print(f"  machine fp32 GEMM limit: {gemm:.1f} GFLOP/s")
            for name, t in med.items():
                if name.startswith("GEMM"):
                    continue
                rate = flops / t / 1e9
                share = f"{100 * rate / gemm:5.1f}% of GEMM" if gemm else ""
                print(f"  {name:42s} {1e3 * t:8.2f} ms  {rate:6.1f} GFLOP/s  {share}")
            fused = med[f"fused{tag}"]
            for name, t in med.items():
                if name.startswith("fused without"):
                    verdict = "pays" if t >= GAIN * fused else "no gain measured here"
                    print(f"  {name[len('fused without '):]:42s} x{t / fused:5.2f} without it: {verdict}")
            if "reference" in med:
                print(f"  fused against reference: x{med['reference'] / fused:.2f}")
                ok &= med["reference"] >= fused
            for name, t in med.items():
                if name.startswith("alternative"):
                    verdict = "faster than fused" if t * GAIN <= fused else "not faster than fused"
                    print(f"  {name[len('alternative: '):]:42s} x{t / fused:5.2f} the fused time: {verdict}")
    print("\nfused no slower than the reference at every size:", "met" if ok else "MISSED")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
