"""Planning kernels per model shape: every candidate path timed on each shape's own planning
call, next to the plain reference path and the machine's fp32 matmul limit, in one run.

Run: ``.venv/bin/python benchmarks/bench_kernel_choice.py`` (``make bench``), about ten minutes at
one thread; ``--shapes cheetah reacher`` for a subset, ``--episodes 1`` for one column, ``--quick``
for a smoke run. It times exactly what ``planning_kernels: auto`` times at the start of a run
(:func:`mbrl_lib.algorithms.planning_kernels.time_planning_calls`, one MPC decision per call for
each of P episodes), for three shapes:

* ``cheetah``: the homework's 3 x (2 x 250) ReLU deterministic ensemble, random shooting with
  1,000 sequences over 15 steps (``halfcheetah_multi_iter``);
* ``pets``: a PETS-size call, a Gaussian ensemble of 5 x (4 x 200) SiLU with TS-inf and 20
  particles, CEM with 500 sequences over 30 steps and 5 iterations (``halfcheetah_pets`` with
  those settings);
* ``reacher``: the second assignment's 7-joint reacher, 3 x (2 x 250) ReLU, random shooting with
  1,000 sequences over 10 steps (``reacher_ablation``).

With ``--mbrl-lib``, the PETS-size call also runs in mbrl-lib 0.2 (``pip install mbrl==0.2.0``; its
pins of hydra-core 1.0 and omegaconf 2.0 do not install on Python 3.11, but hydra-core 1.3 and
omegaconf 2.3 import its models and planners: ``pip install --target DIR --no-deps mbrl==0.2.0
omegaconf==2.3.0 hydra-core==1.3.2 antlr4-python3-runtime==4.9.3 termcolor`` and
``PYTHONPATH=DIR``): its ``GaussianMLP`` ensemble of the same shape with its input normalizer,
``fixed_model`` propagation (TS-inf) with 20 particles and its ``CEMOptimizer`` with the same
population, horizon, iterations and elites, timed interleaved with ours at one episode (mbrl-lib
plans one episode per call). Skipped, with the reason, where ``mbrl`` does not import.

For each: the candidates are timed once as a run times them at its start, and the fastest is
kept; then all are timed again, and the table shows that second timing of every candidate
(``reference``, ``bmm``, ``onednn``, ``int8``, ``bfloat16`` where native; ms per call), which one
was kept, how far the kept one is from the best single candidate of the second timing (the
issue's bound: 3%), the model's GFLOP/s in the kept call (fp32-equivalent FLOPs) as a fraction of
the fastest fp32 matmul measured in the same run (the ``limit``), the best fused float32 call as a
fraction of the limit measured in turn with it (:func:`interleaved_fraction`: the one-thread
matmul rate of a VM drifts between minutes), and how much slower the rule's float32 path
(:func:`mbrl_lib.hardware.cpu_gemm_backend`) is than the kept one.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

THREADS = 1
os.environ.setdefault("OMP_NUM_THREADS", str(THREADS))

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_planning import matmul_gflops  # noqa: E402

from mbrl_lib.algorithms import mpc as mpc_loop  # noqa: E402
from mbrl_lib.algorithms import planning_kernels  # noqa: E402
from mbrl_lib.experiments import load_config  # noqa: E402
from mbrl_lib.hardware import (  # noqa: E402
    cpu_family_model,
    cpu_features,
    cpu_gemm_backend,
    cpu_model,
    native_bf16_matmul,
)

SHAPES = {
    "cheetah": ("halfcheetah_multi_iter", []),
    "pets": ("halfcheetah_pets", ["hidden_size=200", "num_layers=4", "activation=silu", "num_particles=20",
                                  "mpc_num_action_sequences=500", "mpc_horizon=30", "cem_num_iters=5"]),
    "reacher": ("reacher_ablation", []),
}


def limit_gflops(repeats: int) -> float:
    """The fastest fp32 matmul here: MKL's mm, oneDNN's linear, and oneDNN on a packed weight."""
    rates = [matmul_gflops(torch.float32, 4096, 256, 256, repeats)]
    if torch.backends.mkldnn.is_available():
        rates += [matmul_gflops(torch.float32, 4096, 256, 256, repeats, onednn=True, packed=p) for p in (False, True)]
    return max(rates)


def interleaved_fraction(model, make_policy, backend: str, start: np.ndarray, gflop: float,
                         rounds: int, repeats: int) -> tuple[float, float, float]:
    """The float32 call on ``backend`` as a fraction of the fp32 limit, both measured in turn.

    This VM's one-thread matmul rate drifts by up to a third between minutes, so a limit taken
    at the start and end of a run can belong to another speed phase than the call it divides.
    Here each round measures the limit (:func:`limit_gflops`) and then times one planning call;
    returns the median over rounds of the per-round fraction, and its lowest and highest.
    """
    before = model.inference_backend
    try:
        model.inference_backend = backend
        policy = make_policy(torch.float32)
        policy(start)   # warm-up: prepares the packed weights
        fractions = []
        for _ in range(rounds):
            limit = limit_gflops(repeats)
            t0 = time.perf_counter()
            policy(start)
            fractions.append(gflop / (time.perf_counter() - t0) / limit)
    finally:
        model.inference_backend = before
    return float(np.median(fractions)), min(fractions), max(fractions)


def mbrl_lib_pets_call(cfg, task, obs: np.ndarray):
    """A function that makes one PETS-size planning decision with mbrl-lib 0.2 for ``obs``
    (obs_dim,), or the reason it cannot (a string)."""
    try:
        import mbrl.models
        import mbrl.planning
        import mbrl.types
        import omegaconf
    except Exception as err:  # noqa: BLE001 - any import failure is a reason to skip
        return f"mbrl-lib 0.2 does not import here ({type(err).__name__}: {err}); see the module docstring"
    obs_dim, act_dim = task.obs_dim, task.act_dim
    net = mbrl.models.GaussianMLP(obs_dim + act_dim, obs_dim, "cpu", num_layers=cfg.num_layers,  # hidden layers, as ours count them
                                  ensemble_size=cfg.ensemble_size, hid_size=cfg.hidden_size,
                                  propagation_method="fixed_model",
                                  activation_fn_cfg={"_target_": "torch.nn.SiLU"})
    model = mbrl.models.OneDTransitionRewardModel(net, target_is_delta=True, normalize=True, learned_rewards=False)
    rng = np.random.default_rng(0)
    n = 1000
    o = rng.normal(size=(n, obs_dim)).astype(np.float32)
    a = rng.uniform(-1, 1, size=(n, act_dim)).astype(np.float32)
    model.update_normalizer(mbrl.types.TransitionBatch(o, a, o + 0.1 * rng.normal(size=o.shape).astype(np.float32),
                                                       np.zeros(n, np.float32), np.zeros(n, bool), np.zeros(n, bool)))
    reward = task.plan_reward

    def reward_fn(act, next_obs):   # HalfCheetah-v0's reward reads the next state only
        return reward(next_obs, act, next_obs).reshape(-1, 1)

    def term_fn(act, next_obs):
        return torch.zeros(next_obs.shape[0], 1, dtype=torch.bool)

    env = mpc_loop.make_env(cfg, 1)
    model_env = mbrl.models.ModelEnv(_Spaces(env), model, term_fn, reward_fn, generator=torch.Generator().manual_seed(0))
    env.close()
    agent_cfg = omegaconf.OmegaConf.create({
        "_target_": "mbrl.planning.TrajectoryOptimizerAgent", "_recursive_": False,  # hydra 1.3: as 1.0 did
        "action_lb": [-1.0] * act_dim,
        "action_ub": [1.0] * act_dim, "planning_horizon": cfg.mpc_horizon, "replan_freq": 1, "verbose": False,
        "optimizer_cfg": {"_target_": "mbrl.planning.CEMOptimizer", "num_iterations": cfg.cem_num_iters,
                          "elite_ratio": cfg.cem_num_elites / cfg.mpc_num_action_sequences,
                          "population_size": cfg.mpc_num_action_sequences, "alpha": 0.0, "device": "cpu",
                          "lower_bound": "???", "upper_bound": "???", "return_mean_elites": True,
                          "clipped_normal": False}})
    agent = mbrl.planning.create_trajectory_optim_agent_for_model(model_env, agent_cfg, num_particles=cfg.num_particles)

    def decide():
        agent.reset()
        return agent.act(obs)

    return decide


def side_by_side(rounds: int) -> None:
    """The PETS-size call at one episode: mbrl-lib 0.2 against ours (kept candidate and rule)."""
    name, overrides = SHAPES["pets"]
    cfg = load_config(name, overrides=[*overrides, "num_envs=1", "progress=false", f"num_threads={THREADS}"], seed=1)
    task = mpc_loop.get_task(cfg.env_id)
    env = mpc_loop.make_env(cfg, 1)
    obs, _ = env.reset(seed=0)
    env.close()
    theirs = mbrl_lib_pets_call(cfg, task, np.asarray(obs[0], np.float32))
    if isinstance(theirs, str):
        print(f"\nmbrl-lib side by side: skipped: {theirs}")
        return
    model = mpc_loop.build_model(cfg, task.obs_dim, task.act_dim, torch.device("cpu"))
    ours = {}
    for label, dtype in (("ours, float32 (rule)", torch.float32), ("ours, bfloat16", torch.bfloat16)):
        if dtype == torch.bfloat16 and not native_bf16_matmul():
            continue
        policy = mpc_loop.build_mpc_policy(cfg, model, task, seed=0, inference_dtype=dtype)
        ours[label] = lambda policy=policy: policy(np.asarray(obs, np.float32))
    calls = {"mbrl-lib 0.2": theirs, **ours}
    for fn in calls.values():
        fn()
    times: dict[str, list[float]] = {k: [] for k in calls}
    for r in range(max(rounds, 1)):
        for k in list(calls)[r % len(calls):] + list(calls)[:r % len(calls)]:
            t0 = time.perf_counter()
            calls[k]()
            times[k].append(time.perf_counter() - t0)
    med = {k: float(np.median(v)) for k, v in times.items()}
    print("\nPETS-size decision, one episode, mbrl-lib 0.2 beside ours (median of "
          f"{max(rounds, 1)}, interleaved):")
    for k, t in med.items():
        print(f"  {k:<22} {t * 1e3:9.1f} ms   {med['mbrl-lib 0.2'] / t:5.2f}x mbrl-lib")


class _Spaces:
    """The spaces of one environment of a vector env, as mbrl-lib's ModelEnv reads them."""

    def __init__(self, vector_env) -> None:
        self.observation_space = vector_env.single_observation_space
        self.action_space = vector_env.single_action_space


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shapes", nargs="+", choices=list(SHAPES), default=list(SHAPES))
    ap.add_argument("--episodes", type=int, nargs="+", default=[1, 10])
    ap.add_argument("--rounds", type=int, default=3, help="timed calls per candidate (median)")
    ap.add_argument("--quick", action="store_true", help="one round, a smoke run")
    ap.add_argument("--mbrl-lib", action="store_true",
                    help="also time the PETS-size call in mbrl-lib 0.2 (see the module docstring)")
    args = ap.parse_args(argv)
    torch.set_num_threads(THREADS)
    rounds = 1 if args.quick else args.rounds
    load0 = os.getloadavg()
    print(f"{cpu_model()} (family/model {cpu_family_model()}) [{' '.join(cpu_features()) or 'no AVX flags'}], "
          f"torch {torch.__version__}, {THREADS} thread; load average {load0[0]:.2f} at start")
    # measured before and after the planning calls, the higher kept: a one-thread matmul rate
    # here moved between 143 and 246 GFLOP/s from one run to the next on a quiet machine
    repeats = 3 if args.quick else 9
    limit = limit_gflops(repeats)
    print(f"fp32 matmul limit here (fastest of mm / oneDNN / oneDNN packed, 4096x256x256): {limit:.0f} GFLOP/s "
          "(measured again at the end)\n")
    rows = []
    for shape in args.shapes:
        name, overrides = SHAPES[shape]
        for p in args.episodes:
            cfg = load_config(name, overrides=[*overrides, "planning_kernels=auto", "planning_dtype=auto",
                                               f"num_envs={p}", "progress=false", f"num_threads={THREADS}"], seed=1)
            task = mpc_loop.get_task(cfg.env_id)
            model = mpc_loop.build_model(cfg, task.obs_dim, task.act_dim, torch.device("cpu"))
            pairs, _ = planning_kernels.candidates(cfg.planning_kernels, cfg.planning_dtype, model.device)
            env = mpc_loop.make_env(cfg, p)
            obs, _ = env.reset(seed=0)
            env.close()
            t0 = time.perf_counter()

            def make_policy(dtype, cfg=cfg, model=model, task=task):
                return mpc_loop.build_mpc_policy(cfg, model, task, seed=0, inference_dtype=dtype)

            start = np.asarray(obs, np.float32)
            # what a run does at its start: time the candidates, keep the fastest ...
            kept_ms = planning_kernels.time_planning_calls(model, make_policy, pairs, start, rounds)
            kept = min(kept_ms, key=kept_ms.get)
            # ... and what the run then gets: the candidates timed again, afterwards
            ms = planning_kernels.time_planning_calls(model, make_policy, pairs, start, rounds)
            best_single = min(ms.values())
            gflop = mpc_loop.planning_cost(cfg, model, task)["model_gflop_per_decision"] * p
            rule = planning_kernels.candidate_name(cpu_gemm_backend(), "float32")
            cells = [f"{ms[c]:.1f}" if c in ms else "-" for c in ("reference", "bmm", "onednn", "int8", "bfloat16")]
            fused = min((c for c in ("bmm", "onednn") if c in ms), key=ms.get)
            paired = interleaved_fraction(model, make_policy, fused, start, gflop, rounds, repeats)
            rows.append((shape, p, cells, kept, ms[kept] / best_single - 1, gflop / (ms[kept] / 1e3),
                         gflop / (ms[fused] / 1e3), paired, ms[rule] / ms[kept]))
            print(f"  {shape}, {p} episode(s): timed in {time.perf_counter() - t0:.0f} s", flush=True)
    if args.mbrl_lib:
        side_by_side(rounds)
    limit = max(limit, limit_gflops(repeats))
    print(f"\nfp32 matmul limit, the higher of the two measurements: {limit:.0f} GFLOP/s\n")
    print("| shape | P | " + " | ".join(["reference", "bmm", "onednn", "int8", "bfloat16"]) +
          " | kept | kept vs best | kept GFLOP/s (of fp32 limit) | best fp32 fused GFLOP/s (of limit) |"
          " best fp32 fused, paired with the limit: median (range) | rule's path vs kept |")
    print("| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |")
    for shape, p, cells, kept, gap, rate, fp32_rate, (paired, low, high), rule_ratio in rows:
        print(f"| {shape} | {p} | " + " | ".join(cells) + f" | {kept} | {gap:+.1%} | {rate:.0f} ({rate / limit:.0%}) | "
              f"{fp32_rate:.0f} ({fp32_rate / limit:.0%}) | {paired:.0%} ({low:.0%}-{high:.0%}) | {rule_ratio:.2f}x |")
    print("\n(of limit: against the higher of the two limit measurements above; paired: each round measures "
          "the limit, then times one call, and divides the two, so that both come from one speed phase)")
    print(f"\nload average at end {os.getloadavg()[0]:.2f} (the timings are of one thread; another busy "
          "process on the two cores slows every candidate alike, the ratios less than the times)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
