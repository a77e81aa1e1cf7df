"""Algorithm 1 of both assignments: model-based control with on-policy data aggregation.

    D <- random data (initial_batch_size steps)
    for k = 0, 1, ..., num_iters - 1:
        if k > 0: D <- D u {batch_size steps collected with the MPC policy}   (aggregation)
        fit the normalizer on all of D; train f_theta on D starting from theta_{k-1} (warm start)
        evaluate the MPC policy on fresh episodes (never added to D); log; checkpoint

The first iteration therefore evaluates a model of random data alone (the first text's first
experiment); later iterations show what on-policy data adds.
"""

from __future__ import annotations

import warnings

import numpy as np
import torch
from tqdm.auto import tqdm

from mbrl_lib.data import RandomPolicy, ReplayBuffer, collect_episodes
from mbrl_lib.envs import get_task
from mbrl_lib.errors import NumericalError
from mbrl_lib.experiments.budget import Budget
from mbrl_lib.experiments.common import (
    Stopwatch,
    evaluate,
    make_env,
    metrics_row,
    stream_seed,
    torch_generator,
)
from mbrl_lib.experiments.config import ExperimentConfig
from mbrl_lib.experiments.run_folder import Checkpoint, RunFolder
from mbrl_lib.hardware import cpu_features, native_bf16_matmul
from mbrl_lib.models import DynamicsModel
from mbrl_lib.planning import CEM, MPCPolicy, RandomShooting


def build_model(cfg: ExperimentConfig, obs_dim: int, act_dim: int, device: torch.device) -> DynamicsModel:
    torch.manual_seed(stream_seed(cfg.seed, 0, "init"))
    return DynamicsModel(
        obs_dim,
        act_dim,
        ensemble_size=cfg.ensemble_size,
        hidden_sizes=(cfg.hidden_size,) * cfg.num_layers,
        activation=cfg.activation,
        gaussian=cfg.model_head == "gaussian",
        learning_rate=cfg.learning_rate,
        device=device,
    )


def fit_dynamics(cfg: ExperimentConfig, model: DynamicsModel, buffer: ReplayBuffer, iteration: int,
                 losses: list[tuple[int, int, float]]) -> float:
    """Refit the normalizer on the whole buffer, then train (warm start); returns the final loss.

    The per-step losses are appended to ``losses`` as (iteration, global step, loss).
    """
    data = buffer.all()
    model.update_normalizer(data["obs"], data["act"], data["next_obs"])
    result = model.train_steps(
        data,
        num_steps=cfg.num_agent_train_steps_per_iter,
        batch_size=cfg.train_batch_size,
        generator=torch_generator(stream_seed(cfg.seed, iteration, "model"), model.device),
        bootstrap=cfg.model_bootstrap,
        progress=cfg.progress,
    )
    step0 = len(losses)
    losses.extend((iteration, step0 + s + 1, float(v)) for s, v in enumerate(result.losses))
    return float(np.mean(result.losses[-10:])) if result.losses else float("nan")


def build_mpc_policy(cfg: ExperimentConfig, model: DynamicsModel, task, seed: int) -> MPCPolicy:
    """The MPC policy of Algorithm 2 with the configured planner, seeded for this iteration."""
    common = dict(
        num_sequences=cfg.mpc_num_action_sequences,
        horizon=cfg.mpc_horizon,
        act_low=task.act_low,
        act_high=task.act_high,
        warm_start=cfg.mpc_warm_start,
        generator=torch_generator(seed, model.device),
    )
    if cfg.mpc_strategy == "cem":
        planner = CEM(
            num_iters=cfg.cem_num_iters, num_elites=cfg.cem_num_elites, alpha=cfg.cem_alpha, **common
        )
    else:
        planner = RandomShooting(**common)
    return MPCPolicy(
        model,
        task,
        planner,
        propagation=cfg.propagation,
        num_particles=cfg.num_particles,
        inference_dtype=torch.bfloat16 if cfg.planning_dtype == "bfloat16" else None,
        seed=seed + 1,
    )


def run_mpc(cfg: ExperimentConfig, folder: RunFolder, device: torch.device,
             checkpoint: Checkpoint | None = None, budget: Budget | None = None) -> list[dict]:
    """Run (or resume) Algorithm 1; returns the metrics rows. See the module docstring."""
    if cfg.planning_dtype == "bfloat16" and not native_bf16_matmul(device.type):
        warnings.warn(
            "planning_dtype=bfloat16 on a CPU without AMX or AVX512-BF16 "
            f"(has: {' '.join(cpu_features()) or 'none of them'}): bf16 matmuls are emulated "
            "here and planning will be several times slower than in float32. The results "
            "stay valid; for speed use --set planning_dtype=float32.", stacklevel=2)
    task = get_task(cfg.env_id)
    model = build_model(cfg, task.obs_dim, task.act_dim, device)
    capacity = cfg.initial_batch_size + cfg.batch_size * cfg.num_iters + 10_000
    buffer = ReplayBuffer(task.obs_dim, task.act_dim, capacity)
    rows: list[dict] = []
    losses: list[tuple[int, int, float]] = []
    start_iter, env_steps, wall = 0, 0, 0.0
    if checkpoint is not None:
        state = checkpoint.state
        model.load_state_dict(state["model"])
        model.load_optimizer_state_dict(state["optimizer"])
        buffer = ReplayBuffer.load(checkpoint.file("buffer.npz"))
        rows, losses = state["rows"], state["losses"]
        start_iter, env_steps, wall = state["iteration"] + 1, state["env_steps"], state["wall_seconds"]
        if start_iter >= cfg.num_iters:
            print(f"{folder.root}: all {cfg.num_iters} iterations are done already")
            return rows
        folder.catch_up_tensorboard(rows)
    budget = budget or Budget()
    clock = Stopwatch(wall)
    outer = tqdm(range(start_iter, cfg.num_iters), desc=cfg.name, unit="iter", disable=not cfg.progress,
                 initial=start_iter, total=cfg.num_iters)
    for it in outer:
        if not budget.allows(cfg, it, rows):
            break
        try:
            row = _iteration(cfg, it, model, task, buffer, losses, env_steps, clock)
        except NumericalError as err:
            raise NumericalError(
                f"{cfg.name}, iteration {it}: {err}. The run stopped; its folder keeps the checkpoint "
                f"of the last complete iteration. Try a smaller learning_rate (now {cfg.learning_rate:g}), "
                "e.g. --set learning_rate=1e-4 in a fresh run folder") from err
        env_steps = int(row["env_steps"])
        rows.append(row)
        # -- 4. checkpoint first (the resume point), then the human-readable logs
        folder.end_iteration(
            {
                "iteration": it, "env_steps": env_steps, "wall_seconds": clock.total,
                "rows": rows, "losses": losses, "model": model.state_dict(),
                "optimizer": model.optimizer_state_dict(),
            },
            {"buffer": buffer}, rows, losses,
        )
        outer.set_postfix(eval_return=f"{row['eval_return']:.1f}", loss=f"{row['dynamics_loss']:.3f}")
        if not cfg.progress:
            print(f"[{cfg.name}] iter {it}: eval_return {row['eval_return']:.2f} +- {row['eval_return_std']:.2f}, "
                  f"dynamics_loss {row['dynamics_loss']:.4f}, env_steps {env_steps}, {row['iter_seconds']:.0f} s")
    return rows


def _iteration(cfg: ExperimentConfig, it: int, model: DynamicsModel, task, buffer: ReplayBuffer,
               losses: list[tuple[int, int, float]], env_steps: int, clock: Stopwatch) -> dict:
    """Steps 1-3 of one iteration (collect, fit, evaluate); returns its metrics row."""
    iter_clock = Stopwatch()
    # -- 1. data: random steps first, then steps of the current MPC policy (aggregation)
    env = make_env(cfg, cfg.num_envs)
    train_return = float("nan")
    try:
        if it == 0:
            policy = RandomPolicy(env.single_action_space, seed=stream_seed(cfg.seed, it, "collect"))
            n_steps = cfg.initial_batch_size
        else:
            policy = build_mpc_policy(cfg, model, task, stream_seed(cfg.seed, it, "planner"))
            n_steps = cfg.batch_size
        if n_steps > 0:
            res = collect_episodes(
                env, policy, num_steps=n_steps, seed=stream_seed(cfg.seed, it, "collect"),
                progress=cfg.progress, desc=f"iter {it} collect",
            )
            buffer.add_trajectory(res.transitions)
            env_steps += res.num_steps
            train_return = float(res.episode_returns.mean())
    finally:
        env.close()
    collect_seconds = iter_clock.total
    # -- 2. fit the normalizer on the whole buffer, then train (warm start from last iteration)
    dyn_loss = fit_dynamics(cfg, model, buffer, it, losses)
    # -- 3. evaluate MPC with the new model on fresh episodes
    eval_policy = build_mpc_policy(cfg, model, task, stream_seed(cfg.seed, it, "eval"))
    ev = evaluate(cfg, eval_policy, it, cfg.progress)
    # candidates whose imagined return was NaN or infinite (they never won; see Planner)
    nonfinite = sum(p.planner.total_nonfinite for p in (policy, eval_policy) if isinstance(p, MPCPolicy))
    if nonfinite:
        warnings.warn(f"{cfg.name}, iteration {it}: {nonfinite} candidate returns were NaN or "
                      "infinite and were ranked last; the model may be diverging", stacklevel=2)
    return metrics_row(
        iteration=it, env_steps=env_steps, dynamics_loss=dyn_loss, eval_return=ev.mean,
        eval_return_std=ev.std, eval_return_min=ev.min, eval_return_max=ev.max,
        eval_ep_len=ev.mean_len, train_return=train_return,
        buffer_size=len(buffer), iter_seconds=iter_clock.total, wall_seconds=clock.total,
        collect_seconds=collect_seconds, eval_seconds=ev.seconds, planning_nonfinite_returns=nonfinite,
    )


__all__ = ["run_mpc", "build_model", "build_mpc_policy", "fit_dynamics"]
