"""Speed of the fused ensemble against a Python loop of members and against the machine's matmul.

Run: ``.venv/bin/python benchmarks/bench_models.py`` (``make bench``). Takes about a minute.
Every variant is timed in the same run, interleaved (in a new random order each round), and the
median over rounds is reported, so a noisy shared machine affects all variants alike. Make
sure nothing else heavy runs: the load average is printed before and after.

Shapes are the homework's cheetah model: 21-dim states, 6-dim actions, 2 x 250 hidden, ReLU.
"""

from __future__ import annotations

import os
import random
import statistics
import time
from collections.abc import Callable

import numpy as np
import torch
from torch import nn

from mbrl_lib.hardware import cpu_features, cpu_model, native_bf16_matmul
from mbrl_lib.models import DynamicsModel, EnsembleMLP

THREADS = 2
OBS, ACT, HIDDEN, ROWS, TRAIN_BATCH = 21, 6, 250, 1000, 512
SMALL_ROWS = 100   # a small batch, where per-call overhead rather than the matmuls decides
ROUNDS, WARMUP = 30, 3


def interleaved(variants: dict[str, tuple[Callable[[], object], int]],
                rounds: int = ROUNDS) -> tuple[dict[str, float], dict[str, float]]:
    """Median and minimum seconds per call of each variant.

    variants: name -> (fn, calls per sample). The minimum is what the variant achieves when
    the machine leaves it alone; the median is the reported figure.
    """
    names = list(variants)
    for name in names:
        fn, _ = variants[name]
        for _ in range(WARMUP):
            fn()
    samples: dict[str, list[float]] = {n: [] for n in names}
    rng = random.Random(0)
    for _ in range(rounds):
        # a fresh random order every round: no variant always runs first or always after
        # the same neighbour (which leaves the caches in its own state)
        order = rng.sample(names, len(names))
        for name in order:
            fn, inner = variants[name]
            t0 = time.perf_counter()
            for _ in range(inner):
                fn()
            samples[name].append((time.perf_counter() - t0) / inner)
    return ({n: statistics.median(v) for n, v in samples.items()},
            {n: min(v) for n, v in samples.items()})


def mlp_flops(e: int, n: int, sizes: tuple[int, ...]) -> float:
    return 2.0 * e * n * sum(a * b for a, b in zip(sizes[:-1], sizes[1:], strict=True))


def loop_members(e: int, sizes: tuple[int, ...], dtype=torch.float32) -> list[nn.Sequential]:
    members = []
    for _ in range(e):
        mods: list[nn.Module] = []
        for i, (a, b) in enumerate(zip(sizes[:-1], sizes[1:], strict=True)):
            mods.append(nn.Linear(a, b))
            if i < len(sizes) - 2:
                mods.append(nn.ReLU())
        members.append(nn.Sequential(*mods).to(dtype))
    return members


def main() -> None:
    torch.set_num_threads(THREADS)
    torch.manual_seed(0)
    load_before = os.getloadavg()
    flags = " ".join(cpu_features()) or "no AVX2/AVX-512/AMX flags"
    print(f"CPU: {cpu_model()} ({os.cpu_count()} logical cores; {flags})")
    print(f"torch {torch.__version__}, torch threads: {torch.get_num_threads()} (set explicitly), "
          f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset (libgomp default)')}, "
          f"load average before: {load_before[0]:.2f} {load_before[1]:.2f} {load_before[2]:.2f}")
    sizes = (OBS + ACT, HIDDEN, HIDDEN, OBS)

    # ---- the machine's matmul throughput, the reference --------------------------------
    a, b = torch.randn(4096, 256), torch.randn(256, 256)
    a16, b16 = a.bfloat16(), b.bfloat16()
    ba, bb = torch.randn(3, ROWS, HIDDEN), torch.randn(3, HIDDEN, HIDDEN)
    fa, fb = torch.randn(3 * ROWS, HIDDEN), torch.randn(HIDDEN, HIDDEN)
    ref_flops = {"mm fp32 4096x256x256": 2 * 4096 * 256 * 256, "mm bf16 4096x256x256": 2 * 4096 * 256 * 256,
                 "bmm fp32 3x(1000x250x250)": 2 * 3 * ROWS * HIDDEN * HIDDEN,
                 "mm fp32 3000x250x250": 2 * 3 * ROWS * HIDDEN * HIDDEN}

    # ---- ensemble forwards: fused vs loop, E = 3, 5, 10 --------------------------------
    variants: dict[str, tuple[Callable[[], object], int]] = {
        "mm fp32 4096x256x256": (lambda: torch.mm(a, b), 10),
        "mm bf16 4096x256x256": (lambda: torch.mm(a16, b16), 10),
        "bmm fp32 3x(1000x250x250)": (lambda: torch.bmm(ba, bb), 10),
        "mm fp32 3000x250x250": (lambda: torch.mm(fa, fb), 10),
    }
    flops: dict[str, float] = dict(ref_flops)
    rng = np.random.default_rng(0)
    data = {"obs": rng.normal(size=(5000, OBS)).astype(np.float32),
            "act": rng.uniform(-1, 1, size=(5000, ACT)).astype(np.float32)}
    data["next_obs"] = data["obs"] + 0.1 * rng.normal(size=(5000, OBS)).astype(np.float32)

    def dynamics_model(e: int, dtype: torch.dtype = torch.float32, chunk: int | None = None) -> DynamicsModel:
        m = DynamicsModel(OBS, ACT, e, (HIDDEN, HIDDEN), seed=0)
        m.update_normalizer(data["obs"], data["act"], data["next_obs"])
        m.set_inference_dtype(dtype)
        m.inference_chunk_rows = chunk
        return m

    for e, rows in ((3, ROWS), (5, ROWS), (10, ROWS), (3, SMALL_ROWS), (10, SMALL_ROWS)):
        net = EnsembleMLP(e, OBS + ACT, OBS, (HIDDEN, HIDDEN))
        members = loop_members(e, sizes)
        x = torch.randn(e, rows, OBS + ACT)
        obs, act = torch.randn(e, rows, OBS), torch.randn(e, rows, ACT)
        tag = f"E={e}" if rows == ROWS else f"E={e} N={rows}"
        inner = 5 if rows == ROWS else 50
        m_auto, m_one = dynamics_model(e), dynamics_model(e, chunk=0)

        def fused(net=net, x=x):
            with torch.no_grad():
                return net(x)

        def loop(members=members, x=x):
            with torch.no_grad():
                return [m(x[i]) for i, m in enumerate(members)]

        def plain(net=net, x=x):
            # the fused forward as bare baddbmm calls, without row blocks (ablation)
            with torch.no_grad():
                h = x
                for i, layer in enumerate(net.layers):
                    h = torch.baddbmm(layer.bias, h, layer.weight)
                    if i < len(net.layers) - 1:
                        h = torch.relu(h)
                return h

        group = {
            f"loop fwd {tag}": (loop, inner),
            f"fused EnsembleMLP fwd {tag}": (fused, inner),
            f"fused bare baddbmm {tag}": (plain, inner),
            f"predict_members {tag}": (lambda m=m_auto, o=obs, a=act: m.predict_members(o, a), inner),
        }
        if rows == ROWS:
            group[f"predict_members 1 pass {tag}"] = (lambda m=m_one, o=obs, a=act: m.predict_members(o, a), inner)
        variants.update(group)
        flops.update({k: mlp_flops(e, rows, sizes) for k in group})

    # ---- bf16 inference, only where the CPU has native bf16 matmuls ----------------------
    bf16 = native_bf16_matmul()
    if not bf16:
        del variants["mm bf16 4096x256x256"]
        print("bfloat16: skipped, this CPU has neither AMX nor AVX512-BF16 (bf16 matmuls run up to "
              "100x slower than fp32 here)")
    else:
        model16 = dynamics_model(3, torch.bfloat16)
        obs3, act3 = torch.randn(3, ROWS, OBS), torch.randn(3, ROWS, ACT)
        loop16 = loop_members(3, sizes, torch.bfloat16)
        x16 = torch.randn(3, ROWS, OBS + ACT).bfloat16()

        def loop_bf16():
            with torch.no_grad():
                return [m(x16[i]) for i, m in enumerate(loop16)]

        variants["predict_members bf16 E=3"] = (lambda: model16.predict_members(obs3, act3), 5)
        variants["loop fwd bf16 E=3"] = (loop_bf16, 5)
        for k in ("predict_members bf16 E=3", "loop fwd bf16 E=3"):
            flops[k] = mlp_flops(3, ROWS, sizes)

    # ---- one training step: 3 members x 512 rows, forward + backward + Adam ------------
    trainer = DynamicsModel(OBS, ACT, 3, (HIDDEN, HIDDEN), seed=0)
    trainer.update_normalizer(data["obs"], data["act"], data["next_obs"])
    gen = torch.Generator().manual_seed(0)
    steps = 10
    variants["train step E=3 (fused)"] = (lambda: trainer.train_steps(data, steps, TRAIN_BATCH, generator=gen), 1)
    tr_members = loop_members(3, sizes)
    tr_opt = torch.optim.Adam([p for m in tr_members for p in m.parameters()], lr=1e-3)
    xin = torch.randn(5000, OBS + ACT)
    yout = torch.randn(5000, OBS)

    def loop_train():
        for _ in range(steps):
            tr_opt.zero_grad(set_to_none=True)
            loss = 0.0
            for m in tr_members:
                idx = torch.randint(0, 5000, (TRAIN_BATCH,), generator=gen)
                loss = loss + (m(xin[idx]) - yout[idx]).square().mean()
            loss.backward()
            tr_opt.step()

    variants["train step E=3 (loop)"] = (loop_train, 1)
    for k in ("train step E=3 (fused)", "train step E=3 (loop)"):
        flops[k] = 3 * mlp_flops(3, TRAIN_BATCH, sizes) * steps   # backward ~ 2x forward

    t, tmin = interleaved(variants)
    for k in ("train step E=3 (fused)", "train step E=3 (loop)"):
        t[k] /= steps
        tmin[k] /= steps
    flops["train step E=3 (fused)"] /= steps
    flops["train step E=3 (loop)"] /= steps
    load_after = os.getloadavg()

    gf = {k: flops[k] / t[k] / 1e9 for k in t}
    peak32 = gf["mm fp32 4096x256x256"]
    print(f"\nmedian of {ROUNDS} interleaved rounds; fraction = GFLOP/s / fp32 mm 4096x256x256 ({peak32:.0f} GFLOP/s)")
    print(f"{'variant':32s} {'median [ms]':>11s} {'GFLOP/s':>8s} {'fraction':>8s} {'min [ms]':>9s}")
    for k in t:
        print(f"{k:32s} {t[k] * 1e3:11.3f} {gf[k]:8.0f} {gf[k] / peak32:8.2f} {tmin[k] * 1e3:9.3f}")

    print("\nratios (loop time / fused time; > 1 means fused is faster):")
    for e in (3, 5, 10):
        lp = t[f"loop fwd E={e}"]
        print(f"  E={e:2d}: EnsembleMLP.forward {lp / t[f'fused EnsembleMLP fwd E={e}']:.2f}, "
              f"bare baddbmm {lp / t[f'fused bare baddbmm E={e}']:.2f}, "
              f"predict_members {lp / t[f'predict_members E={e}']:.2f}, "
              f"predict_members 1 pass {lp / t[f'predict_members 1 pass E={e}']:.2f}")
    for e in (3, 10):
        tag = f"E={e} N={SMALL_ROWS}"
        print(f"  {tag}: EnsembleMLP.forward {t[f'loop fwd {tag}'] / t[f'fused EnsembleMLP fwd {tag}']:.2f}, "
              f"predict_members {t[f'loop fwd {tag}'] / t[f'predict_members {tag}']:.2f}")
    if bf16:
        print(f"  bf16 speed-up of predict_members E=3 (fp32 / bf16 time): "
              f"{t['predict_members E=3'] / t['predict_members bf16 E=3']:.2f}")
    bmm3 = gf["bmm fp32 3x(1000x250x250)"]
    print(f"  predict_members E=3: {gf['predict_members E=3'] / bmm3:.2f} of bmm fp32 3x(1000x250x250) throughput, "
          f"{gf['predict_members E=3'] / gf['mm fp32 3000x250x250']:.2f} of mm fp32 3000x250x250")
    print(f"  training step loop / fused: {t['train step E=3 (loop)'] / t['train step E=3 (fused)']:.2f}")

    print("\ntargets (medians; fused = predict_members, the planning hot path, and EnsembleMLP.forward):")
    checks = []
    for name, key in (("predict_members", "predict_members E={}"), ("EnsembleMLP.forward", "fused EnsembleMLP fwd E={}")):
        checks += [
            (f"{name} at least as fast as the loop at E=3", t[key.format(3)] <= t["loop fwd E=3"]),
            (f"{name} faster than the loop at E=5", t[key.format(5)] < t["loop fwd E=5"]),
            (f"{name} faster than the loop at E=10", t[key.format(10)] < t["loop fwd E=10"]),
            (f"{name} E=3 >= 60% of fp32 mm 4096x256x256 throughput "
             f"({gf[key.format(3)] / peak32:.0%})", gf[key.format(3)] >= 0.6 * peak32),
        ]
    for text, ok in checks:
        print(f"  [{'met' if ok else 'MISSED'}] {text}")
    print(f"\nload average after: {load_after[0]:.2f} {load_after[1]:.2f} {load_after[2]:.2f} "
          f"(this benchmark itself adds about {THREADS}; much more means the numbers are disturbed)")


if __name__ == "__main__":
    main()
