"""MBPO (Janner et al. 2019) as the second assignment's Problem 6 runs it, on top of SAC.

    D_env <- random data (initial_batch_size steps)
    for k = 0, 1, ..., num_iters - 1:
        if k > 0: D_env <- D_env u {batch_size steps of the current SAC actor}
        if rollout length > 0: fit the normalizer on D_env, train the ensemble (warm start)
        repeat sac_updates_per_iter times:
            branch mbpo_rollouts_per_update model rollouts of length k from states of D_env,
            actions from the current actor, into D_model
            one SAC update on a batch from D_env and D_model
        evaluate the deterministic actor; log; checkpoint

Rollout length 0 is model-free SAC, 1 is Dyna-style, 10 is the assignment's MBPO. Rollouts are
branched in chunks (``ROLLOUT_CHUNK`` updates' worth at once, one batched tensor program per
model step) instead of one per update; within a chunk the actor is the one at the chunk's start.
"""

from __future__ import annotations

import numpy as np
import torch
from tqdm.auto import tqdm

from mbrl_lib.agents.mbpo import ModelReplayBuffer, branch_rollouts, mixed_batch
from mbrl_lib.agents.sac import SACAgent, SACConfig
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
from mbrl_lib.experiments.mpc_loop import build_model, fit_dynamics
from mbrl_lib.experiments.run_folder import Checkpoint, RunFolder

ROLLOUT_CHUNK = 100
"""SAC updates whose model rollouts are branched together in one batch."""


def build_agent(cfg: ExperimentConfig, task, device: torch.device) -> SACAgent:
    config = SACConfig(
        hidden_sizes=(cfg.sac_hidden_size,) * cfg.sac_num_layers,
        actor_lr=cfg.sac_learning_rate,
        critic_lr=cfg.sac_learning_rate,
        alpha_lr=cfg.sac_learning_rate,
        discount=cfg.sac_discount,
        tau=cfg.sac_tau,
        num_critics=cfg.sac_num_critics,
        backup=cfg.sac_backup,
        alpha=cfg.sac_temperature,
        learn_alpha=cfg.sac_learn_temperature,
        batch_size=cfg.sac_batch_size,
    )
    return SACAgent(task.obs_dim, task.act_dim, task.act_low, task.act_high, config, device,
                    seed=stream_seed(cfg.seed, 0, "agent"))


class _StochasticActor:
    """The SAC actor as a data-collection policy (samples actions, as during training)."""

    def __init__(self, agent: SACAgent, deterministic: bool) -> None:
        self.agent, self.deterministic = agent, deterministic

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.agent.act(obs, deterministic=self.deterministic)


def run_mbpo(cfg: ExperimentConfig, folder: RunFolder, device: torch.device,
             checkpoint: Checkpoint | None = None, budget: Budget | None = None) -> list[dict]:
    """Run (or resume) MBPO / Dyna / SAC as the module docstring says; returns the metrics rows."""
    task = get_task(cfg.env_id)
    k = cfg.mbpo_rollout_length
    model = build_model(cfg, task.obs_dim, task.act_dim, device) if k > 0 else None
    agent = build_agent(cfg, task, device)
    capacity = cfg.initial_batch_size + cfg.batch_size * cfg.num_iters + 10_000
    real = ReplayBuffer(task.obs_dim, task.act_dim, capacity)
    imagined = ModelReplayBuffer(task.obs_dim, task.act_dim, cfg.mbpo_model_buffer_size, device) if k > 0 else None
    rows: list[dict] = []
    losses: list[tuple[int, int, float]] = []
    start_iter, env_steps, wall = 0, 0, 0.0
    if checkpoint is not None:
        state = checkpoint.state
        agent.load_state_dict(state["agent"])
        if model is not None:
            model.load_state_dict(state["model"])
            model.load_optimizer_state_dict(state["optimizer"])
            imagined.add(state["model_buffer"])
        real = ReplayBuffer.load(checkpoint.file("buffer.npz"))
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
        iter_clock = Stopwatch()
        # -- 1. real data: random first, then the current (stochastic) SAC actor
        env = make_env(cfg, cfg.num_envs)
        try:
            if it == 0:
                policy, n_steps = RandomPolicy(env.single_action_space, seed=stream_seed(cfg.seed, it, "collect")), cfg.initial_batch_size
            else:
                policy, n_steps = _StochasticActor(agent, deterministic=False), cfg.batch_size
            res = collect_episodes(env, policy, num_steps=max(n_steps, 1), seed=stream_seed(cfg.seed, it, "collect"),
                                   progress=cfg.progress, desc=f"iter {it} collect")
        finally:
            env.close()
        real.add_trajectory(res.transitions)
        env_steps += res.num_steps
        # -- 2. the dynamics model, on real data only
        dyn_loss = float("nan")
        if model is not None:
            try:
                dyn_loss = fit_dynamics(cfg, model, real, it, losses)
            except NumericalError as err:
                raise NumericalError(
                    f"{cfg.name}, iteration {it}: {err}. The run stopped; its folder keeps the checkpoint "
                    f"of the last complete iteration. Try a smaller learning_rate (now {cfg.learning_rate:g}) "
                    "in a fresh run folder") from err
        # -- 3. SAC updates on real + branched model data
        rng = np.random.default_rng(stream_seed(cfg.seed, it, "agent"))
        gen = torch_generator(stream_seed(cfg.seed, it, "agent"), device)
        sac_metrics: dict[str, list[float]] = {}
        branched: dict[str, int] = {}
        bar = tqdm(range(cfg.sac_updates_per_iter), desc=f"iter {it} SAC", leave=False, disable=not cfg.progress)
        for u in bar:
            if imagined is not None and u % ROLLOUT_CHUNK == 0:
                n_branch = min(ROLLOUT_CHUNK, cfg.sac_updates_per_iter - u) * cfg.mbpo_rollouts_per_update
                start = torch.as_tensor(real.sample(n_branch, rng)["obs"], device=device)
                with torch.no_grad():
                    imagined.add(branch_rollouts(model, task, agent.act_tensor, start, k, gen, report=branched))
            if cfg.mbpo_real_ratio is None:  # one agent buffer holding both, as in the assignment
                n_model = 0 if imagined is None else len(imagined)
                ratio = len(real) / (len(real) + n_model)
            else:
                ratio = cfg.mbpo_real_ratio
            batch = mixed_batch(real, imagined, cfg.sac_batch_size, ratio, rng, gen, device=device)
            for key, value in agent.update(batch).items():
                if not np.isfinite(value):
                    raise NumericalError(
                        f"{cfg.name}, iteration {it}: SAC diverged at update {u + 1} of "
                        f"{cfg.sac_updates_per_iter} ({key} = {value}). The run stopped; its folder "
                        "keeps the checkpoint of the last complete iteration. Try a smaller "
                        f"sac_learning_rate (now {cfg.sac_learning_rate:g}) in a fresh run folder")
                sac_metrics.setdefault(key, []).append(value)
        # -- 4. evaluate the deterministic actor
        ev = evaluate(cfg, _StochasticActor(agent, deterministic=True), it, cfg.progress)
        row = metrics_row(
            iteration=it, env_steps=env_steps, dynamics_loss=dyn_loss, eval_return=ev.mean,
            eval_return_std=ev.std, eval_return_min=ev.min, eval_return_max=ev.max,
            eval_ep_len=ev.mean_len,
            train_return=float(res.episode_returns.mean()), buffer_size=len(real),
            iter_seconds=iter_clock.total, wall_seconds=clock.total,
            model_buffer_size=0 if imagined is None else len(imagined),
            model_nonfinite_dropped=branched.get("nonfinite_dropped", 0),
            **{f"sac_{key}": float(np.mean(v[-100:])) for key, v in sac_metrics.items()
               if key in ("critic_loss", "actor_loss", "alpha", "entropy", "q_mean")},
        )
        rows.append(row)
        state = {
            "iteration": it, "env_steps": env_steps, "wall_seconds": clock.total, "rows": rows,
            "losses": losses, "agent": agent.state_dict(),
        }
        if model is not None:
            state.update(model=model.state_dict(), optimizer=model.optimizer_state_dict(),
                         model_buffer=imagined.all())
        folder.end_iteration(state, {"buffer": real}, rows, losses)
        outer.set_postfix(eval_return=f"{ev.mean:.1f}")
        if not cfg.progress:
            print(f"[{cfg.name} k={k}] iter {it}: eval_return {ev.mean:.2f} +- {ev.std:.2f}, "
                  f"env_steps {env_steps}, {iter_clock.total:.0f} s")
    return rows
