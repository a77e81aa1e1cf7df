"""Speed of model-predictive planning on the half-cheetah configuration of the assignment.

What it measures (2 torch threads, set explicitly), as medians over interleaved repeats:

* milliseconds per MPC step and imagined transitions per second (one transition = one
  member's prediction for one candidate at one horizon step) for random shooting and
  4-iteration CEM, 1000 sequences, horizon 15, a 3-member 2x250 ensemble
  (``mbrl_lib.models.DynamicsModel``), the batched HalfCheetah-v0 reward, for 1 and 10
  parallel episodes: with ``mbrl_lib.planning`` in fp32, with int8 hidden layers and (only on
  CPUs with native bf16 matmuls, AMX or AVX512-BF16) with bf16 matmuls, and with a
  straightforward implementation in the style the assignment's starter code suggests
  (written below: a Python loop over members, each a separate ``nn.Sequential``, numpy
  arrays converted to torch and back at every step, the reward in numpy per step, one
  episode at a time);
* fp32 planning also with the other CPU kernels than the ones this CPU gets by default
  (:func:`mbrl_lib.hardware.cpu_gemm_backend`: oneDNN on AMD CPUs, bmm/MKL
  elsewhere), so that every machine shows whether its default is right;
* the machine's fp32 and bf16 matmul throughput in the same run (fp32: the fastest of MKL's
  ``torch.mm`` and oneDNN's linear on the plain and on the packed weight, since MKL runs AVX2
  code on AMD CPUs with AVX-512 and packing pays there), and the
  GFLOP/s that the model forwards reach (alone, and inside a planning step) as a fraction of it.

Measurements wait until no other process is runnable (the 2 cores are shared); the load
seen at every timed call is reported. Run: ``.venv/bin/python benchmarks/bench_planning.py``
(``make bench``); ``--quick`` for a short smoke run.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import sys
import time
from collections.abc import Callable
from pathlib import Path

THREADS = 2
os.environ.setdefault("OMP_NUM_THREADS", str(THREADS))
os.environ.setdefault("MKL_NUM_THREADS", str(THREADS))

import numpy as np  # noqa: E402
import torch  # noqa: E402
from torch import nn  # noqa: E402

torch.set_num_threads(THREADS)

from mbrl_lib.envs import get_task  # noqa: E402
from mbrl_lib.hardware import cpu_features, cpu_gemm_backend, cpu_model, native_bf16_matmul  # noqa: E402
from mbrl_lib.models import DynamicsModel  # noqa: E402
from mbrl_lib.planning import CEM, MPCPolicy, RandomShooting, imagine_returns  # noqa: E402

ENV_ID = "mbrl_lib/HalfCheetah-v0"
OBS_DIM, ACT_DIM = 21, 6
ENSEMBLE, HIDDEN = 3, (250, 250)
NUM_SEQUENCES, HORIZON = 1000, 15
CEM_ITERS, CEM_ELITES, CEM_ALPHA = 4, 20, 1.0
# Goals of the planning issue: fp32 planning at 85% of the machine's fp32 GEMM rate; the
# fastest dtype 1.5x the straightforward implementation (3x on a CPU with AMX).
TARGET_FRACTION = 0.85


# ----------------------------------------------------------------------------- machine


def own_running_threads() -> int:
    """Threads of this process that are runnable now (OpenMP workers spin while they wait)."""
    n = 0
    for stat in Path("/proc/self/task").glob("*/stat"):
        try:
            # state is the field after the parenthesised command name
            if stat.read_text().rsplit(")", 1)[1].split()[0] == "R":
                n += 1
        except (OSError, IndexError):
            pass
    return max(n, 1)


def others_running(samples: int = 10, interval: float = 0.03) -> float:
    """Mean number of runnable tasks of OTHER processes (from /proc/loadavg) over a short window.

    The system-wide count includes this process's own runnable threads (with the spinning
    OpenMP wait policy a worker thread stays runnable between parallel regions), so those
    are subtracted.
    """
    vals = []
    for _ in range(samples):
        try:
            running = int(Path("/proc/loadavg").read_text().split()[3].split("/")[0])
        except (OSError, ValueError, IndexError):
            return float("nan")
        vals.append(max(running - own_running_threads(), 0))
        time.sleep(interval)
    return float(np.mean(vals))


class QuietWaiter:
    """Waits before each timed call until the other runnable tasks average below threshold.

    At most ``per_call`` seconds per call and ``total`` seconds over the whole run: on a
    machine that never gets quiet the benchmark still finishes (and says it was busy).
    """

    def __init__(self, threshold: float, per_call: float, total: float) -> None:
        self.threshold, self.per_call, self.budget = threshold, per_call, total
        self.seen: list[float] = []

    def __call__(self) -> float:
        deadline = time.monotonic() + min(self.per_call, max(self.budget, 0.0))
        t0 = time.monotonic()
        while True:
            busy = others_running()
            if busy < self.threshold or time.monotonic() >= deadline:
                break
            time.sleep(0.5)
        self.budget -= time.monotonic() - t0
        self.seen.append(busy)
        return busy


def median_time(fn: Callable[[], object], repeats: int) -> float:
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def matmul_gflops(dtype: torch.dtype, m: int, k: int, n: int, repeats: int, onednn: bool = False,
                  packed: bool = False) -> float:
    """GFLOP/s of an (m, k) @ (k, n) matmul: ``torch.mm``, or oneDNN's linear if ``onednn``, on
    the weight packed ahead for m rows if ``packed`` (as the fast inference path multiplies)."""
    a = torch.randn(m, k).to(dtype)
    b = torch.randn(k, n).to(dtype)
    out = torch.empty(m, n, dtype=dtype)
    if onednn:
        bt, zero = b.t().contiguous(), torch.zeros(n, dtype=dtype)
        if packed:
            bt = torch.ops.mkldnn._reorder_linear_weight(bt, m)
        fn = lambda: torch.ops.mkldnn._linear_pointwise(a, bt, zero, "none", [], "")  # noqa: E731
    else:
        fn = lambda: torch.mm(a, b, out=out)  # noqa: E731
    fn()
    t = median_time(fn, repeats)
    return 2.0 * m * k * n / t / 1e9


# ----------------------------------------------------------------------------- model


def make_model(seed: int = 0) -> DynamicsModel:
    """The cheetah ensemble with a fitted normalizer (random but realistic statistics)."""
    model = DynamicsModel(OBS_DIM, ACT_DIM, ensemble_size=ENSEMBLE, hidden_sizes=HIDDEN, seed=seed)
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(10_000, OBS_DIM)).astype(np.float32)
    act = rng.uniform(-1, 1, size=(10_000, ACT_DIM)).astype(np.float32)
    nxt = obs + 0.1 * rng.normal(size=obs.shape).astype(np.float32)
    model.update_normalizer(obs, act, nxt)
    return model


def forward_flops_per_row() -> float:
    dims = [OBS_DIM + ACT_DIM, *HIDDEN, OBS_DIM]
    return 2.0 * sum(a * b for a, b in zip(dims[:-1], dims[1:], strict=True))


# ----------------------------------------------------------------------------- straightforward


def cheetah_reward_numpy(next_obs: np.ndarray) -> np.ndarray:
    """HalfCheetah-v0 reward in numpy: forward velocity minus the front-leg posture penalty."""
    penalty = (next_obs[:, 6] > 0.2).astype(np.float32) + (next_obs[:, 7] > 0.0) + (next_obs[:, 8] > 0.0)
    return next_obs[:, 9] - 10.0 * penalty


class StraightforwardMPC:
    """MPC written the way the assignment's starter code suggests (the baseline).

    One ``nn.Sequential`` per member (weights copied from the DynamicsModel, so both compute
    the same function); at every imagined step and for every member, numpy inputs are
    normalized in numpy, converted to torch, pushed through that member, converted back;
    the reward is computed in numpy per step; episodes are planned one after another.
    """

    def __init__(self, model: DynamicsModel, cem_iters: int, seed: int) -> None:
        nz = model.normalizer
        self.eps = nz.eps
        self.obs_mean, self.obs_std = nz.obs_mean.numpy(), nz.obs_std.numpy()
        self.act_mean, self.act_std = nz.act_mean.numpy(), nz.act_std.numpy()
        self.delta_mean, self.delta_std = nz.delta_mean.numpy(), nz.delta_std.numpy()
        layers = model.ensemble.layers
        self.nets: list[nn.Sequential] = []
        for e in range(model.ensemble_size):
            mods: list[nn.Module] = []
            for i, lay in enumerate(layers):
                lin = nn.Linear(lay.weight.shape[1], lay.weight.shape[2])
                with torch.no_grad():
                    lin.weight.copy_(lay.weight[e].T)
                    lin.bias.copy_(lay.bias[e, 0])
                mods.append(lin)
                if i < len(layers) - 1:
                    mods.append(nn.ReLU())
            self.nets.append(nn.Sequential(*mods))
        self.cem_iters = cem_iters
        self.rng = np.random.default_rng(seed)
        self.low, self.high = -np.ones(ACT_DIM, np.float32), np.ones(ACT_DIM, np.float32)

    @torch.no_grad()
    def get_dynamics_predictions(self, i: int, obs: np.ndarray, acs: np.ndarray) -> np.ndarray:
        obs_n = (obs - self.obs_mean) / (self.obs_std + self.eps)
        acs_n = (acs - self.act_mean) / (self.act_std + self.eps)
        x = torch.from_numpy(np.concatenate([obs_n, acs_n], axis=1).astype(np.float32))
        delta_n = self.nets[i](x).numpy()
        return obs + delta_n * (self.delta_std + self.eps) + self.delta_mean

    def evaluate_action_sequences(self, obs: np.ndarray, seqs: np.ndarray) -> np.ndarray:
        """obs (obs_dim,), seqs (K, H, act_dim) -> mean over members of the summed rewards (K,)."""
        E, K = len(self.nets), seqs.shape[0]
        sum_rewards = np.zeros((E, K), dtype=np.float32)
        obs_b = np.tile(obs, (E, K, 1))
        for t in range(seqs.shape[1]):
            acs = seqs[:, t]
            next_obs = np.stack([self.get_dynamics_predictions(i, obs_b[i], acs) for i in range(E)])
            for i in range(E):
                sum_rewards[i] += cheetah_reward_numpy(next_obs[i])
            obs_b = next_obs
        return sum_rewards.mean(axis=0)

    def get_action(self, obs: np.ndarray) -> np.ndarray:
        K, H = NUM_SEQUENCES, HORIZON
        if self.cem_iters == 0:
            seqs = self.rng.uniform(self.low, self.high, size=(K, H, ACT_DIM)).astype(np.float32)
            return seqs[np.argmax(self.evaluate_action_sequences(obs, seqs)), 0]
        mean = std = None
        for i in range(self.cem_iters):
            if i == 0:
                seqs = self.rng.uniform(self.low, self.high, size=(K, H, ACT_DIM))
            else:
                seqs = np.clip(self.rng.normal(mean, std, size=(K, H, ACT_DIM)), self.low, self.high)
            seqs = seqs.astype(np.float32)
            rewards = self.evaluate_action_sequences(obs, seqs)
            elites = seqs[np.argsort(rewards)[-CEM_ELITES:]]
            if i == 0:
                mean, std = elites.mean(0), elites.std(0)
            else:
                mean = CEM_ALPHA * elites.mean(0) + (1 - CEM_ALPHA) * mean
                std = CEM_ALPHA * elites.std(0) + (1 - CEM_ALPHA) * std
        return mean[0]

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.stack([self.get_action(o) for o in obs])


# ----------------------------------------------------------------------------- main


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=7, help="timed calls per variant (median)")
    ap.add_argument("--quick", action="store_true", help="3 repeats, no waiting: a smoke run")
    ap.add_argument("--load-threshold", type=float, default=0.5,
                    help="wait until fewer than this many other tasks are runnable")
    ap.add_argument("--max-wait", type=float, default=900.0,
                    help="seconds to wait for quiet over the whole run (at most 60 s per call)")
    ap.add_argument("--episodes", type=int, nargs="+", default=[1, 10])
    ap.add_argument("--json", type=Path, default=None, help="also write the results here")
    ap.add_argument("--threads", type=int, default=THREADS,
                    help=f"torch threads (default {THREADS}; `mbrl run` experiments here use 1 per run)")
    args = ap.parse_args(argv)
    if args.threads < 1:
        ap.error(f"--threads must be at least 1, got {args.threads}")
    torch.set_num_threads(args.threads)
    repeats = 3 if args.quick else args.repeats
    max_wait = 0.0 if args.quick else args.max_wait

    print("== planning benchmark (half-cheetah config)")
    print(f"cpu: {cpu_model()} ({os.cpu_count()} logical cpus; flags: {' '.join(cpu_features()) or 'none'})")
    bf16 = native_bf16_matmul()
    if not bf16:
        print("bf16: skipped, this CPU has neither AMX nor AVX512-BF16 (bf16 matmuls are emulated "
              "there, up to 100x slower than fp32)")
    target_speedup = 3.0 if "amx_bf16" in cpu_features() else 1.5
    dtypes = {"fp32": torch.float32, "int8": torch.qint8, **({"bf16": torch.bfloat16} if bf16 else {})}
    impls = [f"ours {d}" for d in dtypes]
    default_kernels = cpu_gemm_backend()
    other_kernels = {"bmm": "onednn", "onednn": "bmm"}[default_kernels]
    if other_kernels == "onednn" and not torch.backends.mkldnn.is_available():
        other_kernels = None
    other_impl = f"ours fp32 [{other_kernels}]" if other_kernels else None
    print(f"python {platform.python_version()}, torch {torch.__version__}, numpy {np.__version__}, "
          f"torch threads {torch.get_num_threads()} (set explicitly), "
          f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset (libgomp default)')}")
    print(f"config: {NUM_SEQUENCES} sequences, horizon {HORIZON}, {ENSEMBLE} members of "
          f"{OBS_DIM + ACT_DIM}-{'-'.join(map(str, HIDDEN))}-{OBS_DIM}, CEM {CEM_ITERS} iterations, "
          f"{CEM_ELITES} elites; reward {ENV_ID}")
    load0 = os.getloadavg()
    print(f"load average at start: {load0[0]:.2f} {load0[1]:.2f} {load0[2]:.2f}")
    print(f"fp32 kernels by default here (hardware.cpu_gemm_backend): {default_kernels}"
          + (f"; also timed: {other_kernels}" if other_kernels else ""))

    task = get_task(ENV_ID)
    model = make_model()
    rng = np.random.default_rng(1)
    flops_row = forward_flops_per_row()

    # --- sanity: the baseline computes the same returns as imagine_returns
    base_rs = StraightforwardMPC(model, cem_iters=0, seed=0)
    obs1 = rng.normal(size=(OBS_DIM,)).astype(np.float32)
    seqs = rng.uniform(-1, 1, size=(NUM_SEQUENCES, HORIZON, ACT_DIM)).astype(np.float32)
    r_base = base_rs.evaluate_action_sequences(obs1, seqs)
    with torch.inference_mode():
        r_ours = imagine_returns(model, task, torch.from_numpy(obs1)[None], torch.from_numpy(seqs)[None])[0]
    diff = float(np.max(np.abs(r_base - r_ours.numpy())) / (np.max(np.abs(r_base)) + 1e-9))
    print(f"check: straightforward vs imagine_returns, max relative return difference {diff:.1e}")

    # --- variants: (planner, P, implementation) -> callable doing one MPC step
    # (a variant that returns a float has timed itself)
    variants: dict[tuple[str, int, str], Callable[[], object]] = {}
    for P in args.episodes:
        obs = rng.normal(size=(P, OBS_DIM)).astype(np.float32)
        for pname in ("RS", "CEM4"):
            for impl, inf_dtype in ((f"ours {d}", dt) for d, dt in dtypes.items()):
                if pname == "RS":
                    planner = RandomShooting(NUM_SEQUENCES, HORIZON, task.act_low, task.act_high, seed=0)
                else:
                    planner = CEM(NUM_SEQUENCES, HORIZON, task.act_low, task.act_high, num_iters=CEM_ITERS,
                                  num_elites=CEM_ELITES, alpha=CEM_ALPHA, seed=0)
                policy = MPCPolicy(model, task, planner, inference_dtype=inf_dtype, seed=0)
                variants[(pname, P, impl)] = lambda policy=policy, obs=obs: policy(obs)
            if other_impl:
                planner = (RandomShooting(NUM_SEQUENCES, HORIZON, task.act_low, task.act_high, seed=0) if pname == "RS"
                           else CEM(NUM_SEQUENCES, HORIZON, task.act_low, task.act_high, num_iters=CEM_ITERS,
                                    num_elites=CEM_ELITES, alpha=CEM_ALPHA, seed=0))
                policy = MPCPolicy(model, task, planner, seed=0)

                def with_other_kernels(policy=policy, obs=obs):
                    model.inference_backend = other_kernels
                    try:
                        return policy(obs)
                    finally:
                        model.inference_backend = default_kernels
                variants[(pname, P, other_impl)] = with_other_kernels
            base = StraightforwardMPC(model, cem_iters=0 if pname == "RS" else CEM_ITERS, seed=0)
            variants[(pname, P, "straightforward")] = lambda base=base, obs=obs: base(obs)
        # the model forward alone, at the planning shape (E, P*K, .)
        x = torch.randn(ENSEMBLE, P * NUM_SEQUENCES, OBS_DIM)
        u = torch.rand(ENSEMBLE, P * NUM_SEQUENCES, ACT_DIM) * 2 - 1

        def fwd(dt: torch.dtype, x: torch.Tensor = x, u: torch.Tensor = u) -> float:
            # Self-timed: the first call after a dtype switch rebuilds the model's weight
            # cache, which is not part of a forward; time the second one.
            model.set_inference_dtype(dt)
            with torch.inference_mode():
                model.predict_members(x, u)
                t0 = time.perf_counter()
                model.predict_members(x, u)
                elapsed = time.perf_counter() - t0
            model.set_inference_dtype(torch.float32)
            return elapsed

        for d, dt in dtypes.items():
            variants[("forward", P, d)] = lambda fwd=fwd, dt=dt: fwd(dt)

    mm_shapes = {"fp32 4096x256x256": (torch.float32, 4096, 256, 256, False, False),
                 **({"fp32 4096x256x256 oneDNN": (torch.float32, 4096, 256, 256, True, False),
                     "fp32 4096x256x256 oneDNN packed": (torch.float32, 4096, 256, 256, True, True)}
                    if torch.backends.mkldnn.is_available() else {}),
                 **({"bf16 4096x256x256": (torch.bfloat16, 4096, 256, 256, False, False)} if bf16 else {}),
                 "fp32 2048^3": (torch.float32, 2048, 2048, 2048, False, False)}

    for fn in variants.values():  # warm-up (allocator, weight caches, first-call costs)
        fn()

    times: dict[tuple[str, int, str], list[float]] = {k: [] for k in variants}
    mm: dict[str, list[float]] = {k: [] for k in mm_shapes}
    quiet = QuietWaiter(args.load_threshold, per_call=60.0, total=max_wait)
    keys = list(variants)
    t_start = time.monotonic()
    for r in range(repeats):
        # rotate the order each round: variants interleaved, none always first
        order = keys[r % len(keys):] + keys[: r % len(keys)]
        for name, (dt, m, k, n, onednn, packed) in mm_shapes.items():
            quiet()
            mm[name].append(matmul_gflops(dt, m, k, n, repeats=5 if m < 2048 else 3, onednn=onednn, packed=packed))
        for key in order:
            quiet()
            t0 = time.perf_counter()
            out = variants[key]()
            elapsed = time.perf_counter() - t0
            times[key].append(out if isinstance(out, float) else elapsed)
        print(f"  round {r + 1}/{repeats} done ({time.monotonic() - t_start:.0f} s)", flush=True)
    load1 = os.getloadavg()

    med = {k: statistics.median(v) for k, v in times.items()}
    fastest = {k: min(v) for k, v in times.items()}
    mm_med = {k: statistics.median(v) for k, v in mm.items()}
    fp32_peak = max(v for k, v in mm_med.items() if k.startswith("fp32"))
    bf16_peak = mm_med.get("bf16 4096x256x256")
    print("\nmatmul throughput (median GFLOP/s): " + ", ".join(f"{k}: {v:.0f}" for k, v in mm_med.items()))

    results: dict[str, object] = {"cpu": cpu_model(), "cpu_features": cpu_features(), "torch": torch.__version__, "threads": THREADS,
                                  "matmul_gflops": mm_med, "rows": []}
    print("\n(medians over the repeats; min in brackets)")
    print("| planner | P | implementation | ms / MPC step | imagined transitions/s | model GFLOP/s in step | speed-up vs straightforward |")
    print("| --- | --- | --- | --- | --- | --- | --- |")
    for P in args.episodes:
        for pname in ("RS", "CEM4"):
            iters = 1 if pname == "RS" else CEM_ITERS
            transitions = ENSEMBLE * NUM_SEQUENCES * HORIZON * iters * P
            base_t = med[(pname, P, "straightforward")]
            for impl in ("straightforward", *impls, *([other_impl] if other_impl else [])):
                t = med[(pname, P, impl)]
                gf = transitions * flops_row / t / 1e9
                t_min = fastest[(pname, P, impl)]
                print(f"| {pname} | {P} | {impl} | {1e3 * t:.1f} [{1e3 * t_min:.1f}] | {transitions / t:,.0f} | "
                      f"{gf:.0f} | {base_t / t:.1f}x [{fastest[(pname, P, 'straightforward')] / t_min:.1f}x] |")
                results["rows"].append({"planner": pname, "P": P, "impl": impl, "ms": 1e3 * t,
                                        "transitions_per_s": transitions / t, "gflops": gf,
                                        "speedup": base_t / t})
    print("\nmodel forward alone, (3, P*1000, .) per call:")
    for P in args.episodes:
        for dt in dtypes:
            t = med[("forward", P, dt)]
            gf = ENSEMBLE * NUM_SEQUENCES * P * flops_row / t / 1e9
            of_bf16 = f", {gf / bf16_peak:.0%} of bf16 matmul ({bf16_peak:.0f})" if bf16_peak else ""
            print(f"  P={P:>2} {dt}: {1e3 * t:.2f} ms, {gf:.0f} GFLOP/s (fp32-equivalent) = {gf / fp32_peak:.0%} "
                  f"of fp32 matmul ({fp32_peak:.0f}){of_bf16}")
            results[f"forward_P{P}_{dt}_gflops"] = gf

    print("\ntargets:")
    for P in args.episodes:
        for pname in ("RS", "CEM4"):
            best = min(impls, key=lambda i: med[(pname, P, i)])
            for impl in impls:
                s = med[(pname, P, "straightforward")] / med[(pname, P, impl)]
                ok = "MET" if s >= target_speedup else "not met"
                print(f"  {pname:4} P={P:>2} {impl}: {s:.2f}x the straightforward implementation "
                      f"(target for the fastest, here {best}: {target_speedup:.1f}x): {ok}")
    for P in args.episodes:
        t_fwd = med[("forward", P, "fp32")]
        gf_fwd = ENSEMBLE * NUM_SEQUENCES * P * flops_row / t_fwd / 1e9
        t_rs = med[("RS", P, "ours fp32")]
        steps = {pname: ENSEMBLE * NUM_SEQUENCES * HORIZON * P * (1 if pname == "RS" else CEM_ITERS) * flops_row
                 / med[(pname, P, "ours fp32")] / 1e9 for pname in ("RS", "CEM4")}
        ok = "MET" if min(steps.values()) / fp32_peak >= TARGET_FRACTION else "not met"
        print(f"  P={P:>2} fp32 model forwards: {gf_fwd / fp32_peak:.0%} of fp32 matmul throughput alone, "
              f"{steps['RS'] / fp32_peak:.0%} over a whole RS planning step, {steps['CEM4'] / fp32_peak:.0%} "
              f"over a whole CEM step (target {TARGET_FRACTION:.0%} for both): {ok}")
        print(f"         share of the RS step spent in model forwards: {HORIZON * t_fwd / t_rs:.0%}")
    if other_impl:
        print(f"\nfp32 kernels, the default [{default_kernels}] against [{other_kernels}] (time ratio, > 1: the default is faster):")
        for P in args.episodes:
            for pname in ("RS", "CEM4"):
                r = med[(pname, P, other_impl)] / med[(pname, P, "ours fp32")]
                print(f"  {pname:4} P={P:>2}: x{r:.2f}" + ("" if r >= 1 else "  (the default is SLOWER here)"))
    fastest_dtype = min(dtypes, key=lambda d: sum(med[(p, P, f"ours {d}")] for p in ("RS", "CEM4") for P in args.episodes))
    print(f"\nplanning_dtype auto would pick here: {fastest_dtype} (fastest summed over the rows above; "
          "a run times its own model calls at start-up)")
    results["fastest_dtype"] = fastest_dtype

    busy = np.asarray(quiet.seen)
    print(f"\nload: other runnable tasks before timed calls: median {np.median(busy):.2f}, max {busy.max():.2f} "
          f"(threshold {args.load_threshold}); load average at end {load1[0]:.2f} {load1[1]:.2f} {load1[2]:.2f}")
    if np.median(busy) >= args.load_threshold:
        print("WARNING: the machine was busy during the measurements; the numbers are pessimistic")
    results["load"] = {"start": load0, "end": load1, "others_running_median": float(np.median(busy)),
                       "others_running_max": float(busy.max())}
    if args.json is not None:
        args.json.write_text(json.dumps(results, indent=2, default=str))
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
