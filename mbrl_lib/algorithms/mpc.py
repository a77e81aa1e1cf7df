"""Algorithm 1 of both assignments: model-based control with on-policy data aggregation.

    D <- random data (initial_batch_size steps)
    for k = 0, 1, ..., num_iters - 1:
        if k > 0: D <- D u {batch_size steps collected with the MPC policy}   (aggregation)
        fit the normalizer on all of D; train f_theta on D starting from theta_{k-1} (warm start)
        evaluate the MPC policy on fresh episodes (never added to D); log; checkpoint

The first iteration therefore evaluates a model of random data alone (the first assignment's
first experiment); later iterations show what on-policy data adds. Resume, time budget,
checkpoints and logs are the run's skeleton's (:mod:`mbrl_lib.experiments.skeleton`); a time
budget can also stop a run between the collection of an iteration and its training.
"""

from __future__ import annotations

import warnings
from typing import Any

import numpy as np
import torch

from mbrl_lib.algorithms import planning_kernels
from mbrl_lib.algorithms.base import Algorithm, CheckpointView
from mbrl_lib.algorithms.episodes import evaluate, make_env, metrics_row
from mbrl_lib.algorithms.model_fit import build_model, fit_dynamics
from mbrl_lib.algorithms.planning_kernels import (
    DTYPES,
    KernelChoice,
    calls_per_iteration,
    inherit,
    this_cpu,
)
from mbrl_lib.algorithms.seeding import stream_seed, torch_generator
from mbrl_lib.clock import Stopwatch
from mbrl_lib.configs import ExperimentConfig
from mbrl_lib.data import RandomPolicy, ReplayBuffer, collect_episodes
from mbrl_lib.envs import get_task
from mbrl_lib.hardware import cpu_features, native_bf16_matmul
from mbrl_lib.models import DynamicsModel
from mbrl_lib.planning import MPCPolicy, build_planner


def kernel_choice(cfg: ExperimentConfig, model: DynamicsModel, task, rounds: int = 3) -> KernelChoice:
    """What the run plans with (:mod:`mbrl_lib.algorithms.planning_kernels`): the rule's or the
    config's fixed choice, or, where something is left to choose, the fastest candidate for the
    run's own planner, timed at the episodes it plans at once while collecting (``num_envs``)
    and evaluating, each weighted by its calls per iteration.

    The start states come from a reset of the task (a stream of their own); the timed policies
    draw from their own generators, so the run's random streams are untouched.
    """
    pairs, fixed = planning_kernels.candidates(cfg.planning_kernels, cfg.planning_dtype, model.device)
    if len(pairs) == 1:
        return KernelChoice(*pairs[0], how="rule", episodes=cfg.num_envs, cpu=this_cpu(), fixed=fixed)

    def start_states(n: int) -> np.ndarray:
        env = make_env(cfg, n)
        try:
            obs, _ = env.reset(seed=stream_seed(cfg.seed, 0, "kernels"))
        finally:
            env.close()
        return np.asarray(obs, dtype=np.float32)

    episode_length = cfg.ep_len or task.episode_length
    collect_calls = calls_per_iteration(cfg.batch_size, cfg.num_envs)
    n_eval = cfg.num_eval_trajectories
    eval_parallel = min(cfg.num_envs, n_eval) if n_eval else 0
    eval_calls = episode_length * calls_per_iteration(n_eval, eval_parallel) if n_eval else 0.0
    shapes = [(start_states(cfg.num_envs), collect_calls + (eval_calls if eval_parallel == cfg.num_envs else 0.0))]
    if eval_parallel and eval_parallel != cfg.num_envs:
        shapes.append((start_states(eval_parallel), eval_calls))

    def make_policy(dtype: torch.dtype) -> MPCPolicy:
        return build_mpc_policy(cfg, model, task, seed=0, inference_dtype=dtype)

    return planning_kernels.choose_kernels(model, make_policy, pairs, fixed, shapes, rounds)


def build_mpc_policy(cfg: ExperimentConfig, model: DynamicsModel, task, seed: int,
                     inference_dtype: torch.dtype | None = None) -> MPCPolicy:
    """The MPC policy of Algorithm 2 with the configured planner, seeded for this iteration.

    ``inference_dtype``: the model's dtype while planning; None: the one ``cfg.planning_dtype``
    names (``auto`` is timed here, with :func:`kernel_choice`, which also sets the model's
    float32 kernels; a run chooses once, see :class:`MPCWithAggregation`).
    """
    if inference_dtype is None:
        if cfg.planning_dtype == "auto":
            choice = kernel_choice(cfg, model, task)
            model.inference_backend = choice.backend
            inference_dtype = DTYPES[choice.dtype]
        else:
            inference_dtype = DTYPES[cfg.planning_dtype]
    common = dict(
        num_sequences=cfg.mpc_num_action_sequences,
        horizon=cfg.mpc_horizon,
        act_low=task.act_low,
        act_high=task.act_high,
        warm_start=cfg.mpc_warm_start,
        generator=torch_generator(seed, model.device),
    )
    planner = build_planner(cfg, **common)         # the registry: mpc_strategy -> planner class
    return MPCPolicy(
        model,
        task,
        planner,
        propagation=cfg.propagation,
        num_particles=cfg.num_particles,
        inference_dtype=None if inference_dtype == torch.float32 else inference_dtype,
        seed=seed + 1,
    )


class MPCWithAggregation(Algorithm):
    """The module docstring's loop, one :meth:`iteration` at a time: :meth:`collect` (step 1),
    then :meth:`finish` (fit and evaluate), between which a time budget may stop the run."""

    splits_iterations = True

    def __init__(self, cfg: ExperimentConfig, device: torch.device) -> None:
        if cfg.planning_dtype == "bfloat16" and not native_bf16_matmul(device.type):
            # only when forced (allow_slow_bfloat16; run_experiment refuses it otherwise)
            warnings.warn(
                "planning_dtype=bfloat16 on a CPU without AMX or AVX512-BF16 "
                f"(has: {' '.join(cpu_features()) or 'none of them'}): bf16 matmuls are emulated "
                "here and planning will be many times slower than in float32. The results "
                "stay valid; for speed use --set planning_dtype=float32.", stacklevel=2)
        self.cfg = cfg
        self.task = get_task(cfg.env_id)
        self.model = build_model(cfg, self.task.obs_dim, self.task.act_dim, device)
        # the kernels and dtype it plans with: chosen (timed, where something is left to choose)
        # at the first run_info(), or inherited from the run's first segment on a resume
        self.kernels: KernelChoice | None = None
        self.inference_dtype = torch.float32
        capacity = cfg.initial_batch_size + cfg.batch_size * cfg.num_iters + 10_000
        self.buffer = ReplayBuffer(self.task.obs_dim, self.task.act_dim, capacity)
        self.env_steps, self.losses = 0, []

    def inherit_run_info(self, info: dict[str, Any]) -> None:
        recorded = info.get("planning", {}).get("kernels")
        if recorded:        # a seed plans with the kernels it started with, on any CPU
            self._use_kernels(inherit(recorded))

    def _use_kernels(self, choice: KernelChoice) -> None:
        self.kernels = choice
        self.model.inference_backend = choice.backend
        self.inference_dtype = DTYPES[choice.dtype]

    def _ensure_kernels(self) -> None:
        if self.kernels is None:
            self._use_kernels(kernel_choice(self.cfg, self.model, self.task))

    def iteration(self, it: int, clock: Stopwatch) -> dict[str, Any]:
        return self.finish(it, self.collect(it), clock)

    def collect(self, it: int) -> dict[str, Any]:
        self._ensure_kernels()
        cfg, model, task = self.cfg, self.model, self.task
        phase = Stopwatch()
        # -- 1. data: random steps first, then steps of the current MPC policy (aggregation)
        env = make_env(cfg, cfg.num_envs)
        train, nonfinite = np.zeros(0), 0
        try:
            if it == 0:
                policy = RandomPolicy(env.single_action_space, seed=stream_seed(cfg.seed, it, "collect"))
                n_steps = cfg.initial_batch_size
            else:
                policy = build_mpc_policy(cfg, model, task, stream_seed(cfg.seed, it, "planner"),
                                          self.inference_dtype)
                n_steps = cfg.batch_size
            if n_steps > 0:
                res = collect_episodes(
                    env, policy, num_steps=n_steps, seed=stream_seed(cfg.seed, it, "collect"),
                    progress=cfg.progress, desc=f"iter {it} collect",
                )
                self.buffer.add_trajectory(res.transitions)
                self.env_steps += res.num_steps
                train = res.episode_returns
            if isinstance(policy, MPCPolicy):
                nonfinite = int(policy.planner.total_nonfinite)
        finally:
            env.close()
        nan = float("nan")
        # the collected episodes' returns: the first assignment's log reports these, its
        # on-policy paths being its only episodes (num_eval_trajectories 0)
        return {"train_return": float(train.mean()) if len(train) else nan,
                "train_return_std": float(train.std()) if len(train) else nan,
                "train_return_min": float(train.min()) if len(train) else nan,
                "train_return_max": float(train.max()) if len(train) else nan,
                "train_episodes": len(train), "nonfinite": nonfinite, "seconds": phase.total}

    def finish(self, it: int, collected: dict[str, Any], clock: Stopwatch) -> dict[str, Any]:
        self._ensure_kernels()
        cfg, model, task = self.cfg, self.model, self.task
        # -- 2. fit the normalizer on the whole buffer, then train (warm start from last iteration)
        dyn_loss = fit_dynamics(cfg, model, self.buffer, it, self.losses)
        # -- 3. evaluate MPC with the new model on fresh episodes
        eval_policy = build_mpc_policy(cfg, model, task, stream_seed(cfg.seed, it, "eval"),
                                       self.inference_dtype)
        ev = evaluate(cfg, eval_policy, it, cfg.progress)
        # candidates whose imagined return was NaN or infinite (they never won; see Planner)
        nonfinite = int(collected["nonfinite"]) + eval_policy.planner.total_nonfinite
        if nonfinite:
            warnings.warn(f"{cfg.name}, iteration {it}: {nonfinite} candidate returns were NaN or "
                          "infinite and were ranked last; the model may be diverging", stacklevel=2)
        return metrics_row(
            dynamics_loss=dyn_loss, eval_return=ev.mean, eval_return_std=ev.std, eval_return_min=ev.min,
            eval_return_max=ev.max, eval_ep_len=ev.mean_len, train_return=collected["train_return"],
            # a collection checkpointed by an older mbrl_lib has the mean only
            **{k: collected.get(k, float("nan")) for k in ("train_return_std", "train_return_min",
                                                           "train_return_max", "train_episodes")},
            buffer_size=len(self.buffer), collect_seconds=collected["seconds"], eval_seconds=ev.seconds,
            planning_nonfinite_returns=nonfinite,
        )

    def state(self) -> dict[str, Any]:
        return {"model": self.model.state_dict(), "optimizer": self.model.optimizer_state_dict()}

    def buffers(self) -> dict[str, Any]:
        return {"buffer": self.buffer}

    def restore(self, checkpoint: CheckpointView) -> None:
        self.model.load_state_dict(checkpoint.state["model"])
        self.model.load_optimizer_state_dict(checkpoint.state["optimizer"])
        self.buffer = ReplayBuffer.load(checkpoint.file("buffer.npz"))

    def advice(self, cfg: ExperimentConfig) -> str:
        return (f"Try a smaller learning_rate (now {cfg.learning_rate:g}), e.g. --set learning_rate=1e-4 "
                "in a fresh run folder")

    def run_info(self) -> dict[str, Any]:
        self._ensure_kernels()
        planning = planning_cost(self.cfg, self.model, self.task)
        planning["dtype"] = self.kernels.dtype
        # the kernels of the planning dtype here (int8, reference, oneDNN or bmm for float32)
        planning["cpu_gemm"] = self.model.inference_kernels(self.inference_dtype)
        planning["kernels"] = self.kernels.to_dict()
        # each segment keeps what it planned with (a resume inherits the first segment's choice)
        return {"planning": planning,
                "segment": {"planning_dtype": planning["dtype"], "cpu_gemm": planning["cpu_gemm"],
                            "kernels": self.kernels.how}}

    def summary(self, row: dict[str, Any]) -> str:
        if not np.isnan(row["eval_return"]):
            returns = f"eval_return {row['eval_return']:.2f} +- {row['eval_return_std']:.2f}"
        elif row.get("train_episodes"):   # no evaluation episodes: the paths it collected are the report
            returns = (f"return of the {int(row['train_episodes'])} collected paths {row['train_return']:.2f} "
                       f"+- {row.get('train_return_std', float('nan')):.2f}")
        else:
            returns = "no evaluation episodes (a model-only run)"
        return (f"{returns}, dynamics_loss {row['dynamics_loss']:.4f}, env_steps {row['env_steps']}, "
                f"{row['iter_seconds']:.0f} s")


def planning_cost(cfg: ExperimentConfig, model: DynamicsModel, task) -> dict[str, Any]:
    """What one planning decision costs: candidates, member rollouts, model FLOPs (with the
    model head and the propagation that decide the rollouts, so run_info.json says both).

    A decision scores ``candidates`` sequences of ``horizon`` steps; each is imagined by every
    member (``propagation: expectation``) or by ``num_particles`` particles of one member each
    (TS1 / TS-inf). A member's step costs ``2 * sum(n_in * n_out)`` FLOPs over its layers
    (one multiply and one add per weight; biases, activations and normalization left out).
    Ten episodes planned in one call are ten decisions.
    """
    planner = build_mpc_policy(cfg, model, task, seed=0, inference_dtype=torch.float32).planner
    candidates = planner.evaluations_per_decision()
    rollouts = model.ensemble_size if cfg.propagation == "expectation" else cfg.num_particles
    widths = [task.obs_dim + task.act_dim, *([cfg.hidden_size] * cfg.num_layers),
              task.obs_dim * (2 if cfg.model_head == "gaussian" else 1)]
    flops_per_step = 2 * sum(a * b for a, b in zip(widths, widths[1:], strict=False))
    return {
        "planner": cfg.mpc_strategy, "candidates_per_decision": candidates,
        "model_head": cfg.model_head, "propagation": cfg.propagation,
        "rollouts_per_candidate": rollouts, "horizon": cfg.mpc_horizon,
        "member_steps_per_decision": candidates * rollouts * cfg.mpc_horizon,
        "model_flops_per_member_step": flops_per_step,
        "model_gflop_per_decision": round(candidates * rollouts * cfg.mpc_horizon * flops_per_step / 1e9, 4),
    }


__all__ = ["MPCWithAggregation", "build_mpc_policy", "kernel_choice", "planning_cost"]
