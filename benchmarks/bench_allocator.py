"""Does keeping freed memory in the process pay for planning? (``hardware.keep_freed_memory``)

oneDNN's linear returns a fresh tensor per call. With glibc's default malloc thresholds, a
freed block of a few MB goes back to the operating system and is page-faulted in again at the
next call; :func:`mbrl_lib.hardware.keep_freed_memory` raises the thresholds so that it stays,
and planning then hands the oneDNN kernels whole batches instead of blocks of 2,048 rows
(:meth:`mbrl_lib.models.DynamicsModel.preferred_cpu_rows_per_call`).

malloc's thresholds cannot be put back once raised, so each setting runs in a child process
of its own, the children alternating over the rounds:

* ``kept``: the library's default on a glibc machine with the oneDNN kernels (freed memory
  kept, whole batches);
* ``blocks``: glibc's defaults and blocks of 2,048 rows (the default before, and still the
  default off glibc or with the bmm kernels);
* ``whole``: glibc's defaults and whole batches (why the blocks were needed).

Each child times one MPC step (random shooting and 4-iteration CEM, 1,000 candidates, horizon
15, the 3-member 27-250-250-21 cheetah ensemble of ``bench_planning.py``, fp32, 2 threads) for
1 and 10 episodes, and the bare forward of 3 x 10,000 rows; the parent prints medians over
the rounds and the ratios to ``kept``. Where the fp32 kernels are not oneDNN's (Intel CPUs,
AVX2-only AMD ones) all three settings plan alike and the script says so.
Run: ``.venv/bin/python benchmarks/bench_allocator.py`` (``make bench``); ``--rounds N``.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
from pathlib import Path

THREADS = 2
MODES = ("kept", "blocks", "whole")


def child(mode: str) -> dict[str, float]:
    os.environ.setdefault("OMP_NUM_THREADS", str(THREADS))
    import torch

    torch.set_num_threads(THREADS)
    import mbrl_lib.models.inference as inference

    if mode != "kept":             # glibc's defaults: the library is kept from raising them
        inference.keep_freed_memory = lambda: False
    sys.path.insert(0, str(Path(__file__).parent))
    import bench_planning as bp

    from mbrl_lib.envs import get_task
    from mbrl_lib.planning import CEM, MPCPolicy, RandomShooting

    task = get_task(bp.ENV_ID)
    model = bp.make_model()
    chunk = None if mode == "whole" else "auto"

    def median_seconds(fn, n: int) -> float:
        fn()
        fn()                                     # warm-up: weights packed, buffers allocated
        return bp.median_time(fn, n)

    common = dict(num_sequences=bp.NUM_SEQUENCES, horizon=bp.HORIZON, act_low=task.act_low, act_high=task.act_high)
    out = {}
    for episodes in (1, 10):
        obs = torch.zeros(episodes, bp.OBS_DIM)
        rs = MPCPolicy(model, task, RandomShooting(generator=torch.Generator().manual_seed(0), **common),
                       seed=1, chunk_size=chunk)
        cem = MPCPolicy(model, task, CEM(num_iters=bp.CEM_ITERS, num_elites=bp.CEM_ELITES, alpha=bp.CEM_ALPHA,
                                         generator=torch.Generator().manual_seed(0), **common),
                        seed=1, chunk_size=chunk)
        out[f"RS P={episodes}"] = median_seconds(lambda rs=rs, obs=obs: rs.plan(obs), 20 if episodes == 1 else 6)
        out[f"CEM P={episodes}"] = median_seconds(lambda cem=cem, obs=obs: cem.plan(obs), 8 if episodes == 1 else 3)
    x, u = torch.randn(3, 10_000, bp.OBS_DIM), torch.randn(3, 10_000, bp.ACT_DIM)
    with torch.inference_mode():
        out["forward 3 x 10,000"] = median_seconds(lambda: model.predict_members(x, u), 10)
    out["kernels"] = model.inference_kernels(torch.float32)
    out["preferred_rows"] = model.preferred_cpu_rows_per_call
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--rounds", type=int, default=3, help="children per setting, alternating (default 3)")
    ap.add_argument("--child", choices=MODES, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.child)))
        return 0
    sys.path.insert(0, str(Path(__file__).parent.parent))
    from mbrl_lib.hardware import cpu_features, cpu_gemm_backend, cpu_model

    print("== allocator benchmark (planning with freed memory kept or not)")
    print(f"cpu: {cpu_model()} (flags: {' '.join(cpu_features())}), {THREADS} torch threads, "
          f"OMP_WAIT_POLICY={os.environ.get('OMP_WAIT_POLICY', 'unset')}")
    sys.path.insert(0, str(Path(__file__).parent))
    from bench_planning import others_running

    env = {**os.environ, "PYTHONPATH": str(Path(__file__).parent.parent)}
    runs: dict[str, list[dict]] = {m: [] for m in MODES}
    busy = []                     # other processes' runnable tasks just before each child
    for r in range(args.rounds):
        for mode in MODES[r % len(MODES):] + MODES[: r % len(MODES)]:
            busy.append(others_running())
            done = subprocess.run([sys.executable, __file__, "--child", mode], env=env, capture_output=True,
                                  text=True, check=True)
            runs[mode].append(json.loads(done.stdout.strip().splitlines()[-1]))
        print(f"  round {r + 1}/{args.rounds} done", flush=True)
    first = runs["kept"][0]
    print(f"fp32 kernels here: {first['kernels']} (hardware.cpu_gemm_backend: {cpu_gemm_backend()}); rows per "
          f"call planning asks for with freed memory kept: {first['preferred_rows'] or 'no preference (blocks of 2,048)'}")
    keys = [k for k in first if k not in ("kernels", "preferred_rows")]
    med = {m: {k: statistics.median(run[k] for run in runs[m]) for k in keys} for m in MODES}
    print("\n| measurement | kept (default) | blocks (glibc defaults) | whole (glibc defaults) |")
    print("| --- | --- | --- | --- |")
    for k in keys:
        kept = med["kept"][k]
        cells = [f"{1e3 * kept:.1f} ms"] + [f"{1e3 * med[m][k]:.1f} ms (x{med[m][k] / kept:.2f})" for m in MODES[1:]]
        print(f"| {k} | " + " | ".join(cells) + " |")
    print("(x: time against kept; > 1: keeping freed memory is faster)")
    if first["kernels"] != "onednn":
        print("the fp32 kernels here are not oneDNN's: planning asks for no other block size, so the "
              "kept and blocks columns plan alike")
    print(f"load: other runnable tasks before each child: median {statistics.median(busy):.2f}, max {max(busy):.2f}")
    if statistics.median(busy) >= 0.5:
        print("WARNING: other work was running; the numbers are pessimistic")
    return 0


if __name__ == "__main__":
    sys.exit(main())
