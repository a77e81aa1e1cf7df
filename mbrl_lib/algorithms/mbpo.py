"""MBPO (Janner et al. 2019) as the second assignment's Problem 6 runs it, on top of SAC.

    D_env <- random data (initial_batch_size steps)
    for k = 0, 1, ..., num_iters - 1:
        if k > 0: D_env <- D_env u {batch_size steps of the current SAC actor}
        if rollout length > 0: fit the normalizer on D_env, train the ensemble (warm start)
        repeat sac_updates_per_iter times:
            branch mbpo_rollouts_per_update model rollouts of length k from states of D_env,
            actions from the current actor, next states the ensemble's mean, into D_model
            one SAC update on a batch drawn uniformly from D_env u D_model
        evaluate the deterministic actor; log; checkpoint

Rollout length 0 is model-free SAC, 1 is Dyna-style, 10 is the assignment's MBPO. That is the
order of the assignment's reference code: one rollout from one real start state before every
update, into the agent's one replay buffer of real and model data (sampling uniformly from
D_env u D_model is that buffer, which never fills here: the number of real rows in a batch is
binomial, as from one buffer). Two choices are kept as options, to be measured against it:
``mbpo_rollout_member: random`` (a random member per step, MBPO's paper) and
``mbpo_rollout_chunk`` > 1 (the rollouts of that many updates branched in one batch with the
actor at the chunk's start, faster).
The whole procedure is :meth:`MBPO.iteration`, top to bottom; resume, time budget,
checkpoints and logs are the run's skeleton's (:mod:`mbrl_lib.experiments.skeleton`).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from mbrl_lib.agents.mbpo import branch_rollouts, mixed_batch
from mbrl_lib.agents.sac import SACAgent, SACConfig
from mbrl_lib.algorithms.base import Algorithm, CheckpointView
from mbrl_lib.algorithms.episodes import evaluate, make_env, metrics_row, model_errors_on
from mbrl_lib.algorithms.model_fit import build_model, fit_dynamics
from mbrl_lib.algorithms.seeding import stream_seed, torch_generator
from mbrl_lib.clock import Stopwatch
from mbrl_lib.configs import ExperimentConfig
from mbrl_lib.data import ModelReplayBuffer, RandomPolicy, ReplayBuffer, collect_episodes
from mbrl_lib.envs import get_task
from mbrl_lib.errors import NumericalError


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
        target_entropy=cfg.sac_target_entropy,
        batch_size=cfg.sac_batch_size,
        fused_adam=cfg.sac_fused_adam,
        linear_kernels=cfg.sac_linear_kernels,
    )
    return SACAgent(task.obs_dim, task.act_dim, task.act_low, task.act_high, config, device,
                    seed=stream_seed(cfg.seed, 0, "agent"))


class _StochasticActor:
    """The SAC actor as a data-collection policy (samples actions, as during training)."""

    def __init__(self, agent: SACAgent, deterministic: bool) -> None:
        self.agent, self.deterministic = agent, deterministic

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return self.agent.act(obs, deterministic=self.deterministic)


class MBPO(Algorithm):
    """SAC on real and model data: the module docstring's loop, one :meth:`iteration` at a time."""

    def __init__(self, cfg: ExperimentConfig, device: torch.device) -> None:
        self.cfg, self.device = cfg, device
        self.task = task = get_task(cfg.env_id)
        self.k = cfg.mbpo_rollout_length
        self.model = build_model(cfg, task.obs_dim, task.act_dim, device) if self.k > 0 else None
        self.agent = build_agent(cfg, task, device)
        capacity = cfg.initial_batch_size + cfg.batch_size * cfg.num_iters + 10_000
        self.real = ReplayBuffer(task.obs_dim, task.act_dim, capacity)
        self.imagined = (ModelReplayBuffer(task.obs_dim, task.act_dim, cfg.mbpo_model_buffer_size, device)
                         if self.k > 0 else None)
        self.env_steps, self.losses = 0, []

    def iteration(self, it: int, clock: Stopwatch) -> dict[str, Any]:
        cfg, task, agent, model, real, imagined, k = (
            self.cfg, self.task, self.agent, self.model, self.real, self.imagined, self.k)
        # -- 1. real data: random first, then the current (stochastic) SAC actor
        env = make_env(cfg, cfg.num_envs)
        try:
            if it == 0:
                policy = RandomPolicy(env.single_action_space, seed=stream_seed(cfg.seed, it, "collect"))
                n_steps = cfg.initial_batch_size
            else:
                policy, n_steps = _StochasticActor(agent, deterministic=False), cfg.batch_size
            res = collect_episodes(env, policy, num_steps=max(n_steps, 1), seed=stream_seed(cfg.seed, it, "collect"),
                                   progress=cfg.progress, desc=f"iter {it} collect")
        finally:
            env.close()
        real.add_trajectory(res.transitions)
        self.env_steps += res.num_steps
        # -- 2. the dynamics model, on real data only
        dyn_loss = fit_dynamics(cfg, model, real, it, self.losses) if model is not None else float("nan")
        # -- 3. SAC updates on real + branched model data
        rng = np.random.default_rng(stream_seed(cfg.seed, it, "agent"))
        gen = torch_generator(stream_seed(cfg.seed, it, "agent"), self.device)
        sac_metrics: dict[str, list[float]] = {}
        branched: dict[str, int] = {}
        real_fractions: list[float] = []
        bar = tqdm(range(cfg.sac_updates_per_iter), desc=f"iter {it} SAC", leave=False, disable=not cfg.progress)
        for u in bar:
            chunk = cfg.mbpo_rollout_chunk
            if imagined is not None and u % chunk == 0:
                n_branch = min(chunk, cfg.sac_updates_per_iter - u) * cfg.mbpo_rollouts_per_update
                start = torch.as_tensor(real.sample(n_branch, rng)["obs"], device=self.device)
                with torch.no_grad():   # diverged branches are dropped and counted (branched)
                    imagined.add(branch_rollouts(model, task, agent.act_tensor, start, k, gen, report=branched,
                                                 member=cfg.mbpo_rollout_member))
            if imagined is None:             # model-free SAC: real data only
                ratio = 1.0
            elif cfg.mbpo_real_ratio is None:  # one agent buffer holding both, as in the assignment
                # B uniform draws from one buffer of both: a binomial number of them are real
                share = len(real) / (len(real) + len(imagined))
                ratio = rng.binomial(cfg.sac_batch_size, share) / cfg.sac_batch_size
            else:
                ratio = cfg.mbpo_real_ratio
            batch = mixed_batch(real, imagined, cfg.sac_batch_size, ratio, rng, gen, device=self.device)
            real_fractions.append(ratio if imagined is not None and len(imagined) else 1.0)
            for key, value in agent.update(batch).items():
                if not np.isfinite(value):
                    raise NumericalError(
                        f"SAC diverged at update {u + 1} of {cfg.sac_updates_per_iter} ({key} = {value})")
                sac_metrics.setdefault(key, []).append(value)
        # -- 4. evaluate the deterministic actor
        ev = evaluate(cfg, _StochasticActor(agent, deterministic=True), it, cfg.progress)
        # what may explain a ranking of the rollout lengths: the model's error on the evaluation
        # episodes (real states it never trained on) over one step and over k, the share of model
        # data the SAC batches drew from, and the scale of the critics' targets
        one_step, k_step = (model_errors_on(model, ev.trajectories, k) if model is not None
                            else (float("nan"), float("nan")))
        return metrics_row(
            dynamics_loss=dyn_loss, eval_return=ev.mean, eval_return_std=ev.std, eval_return_min=ev.min,
            eval_return_max=ev.max, eval_ep_len=ev.mean_len, train_return=float(res.episode_returns.mean()),
            buffer_size=len(real), model_buffer_size=0 if imagined is None else len(imagined),
            model_nonfinite_dropped=branched.get("nonfinite_dropped", 0),
            model_error_1step=one_step, model_error_kstep=k_step,
            sac_real_fraction=float(np.mean(real_fractions)) if real_fractions else float("nan"),
            **{f"sac_{key}": float(np.mean(v[-100:])) for key, v in sac_metrics.items()
               if key in ("critic_loss", "actor_loss", "alpha", "entropy", "q_mean", "target_mean")},
        )

    def state(self) -> dict[str, Any]:
        state = {"agent": self.agent.state_dict()}
        if self.model is not None:
            state.update(model=self.model.state_dict(), optimizer=self.model.optimizer_state_dict())
        return state

    def buffers(self) -> dict[str, Any]:
        # the model buffer carries over into the next iteration (it is sampled from its first
        # update on), so it is part of the resume point; in its own file, each state once
        return {"buffer": self.real, **({"model_buffer": self.imagined} if self.imagined is not None else {})}

    def restore(self, checkpoint: CheckpointView) -> None:
        state = checkpoint.state
        self.agent.load_state_dict(state["agent"])
        if self.model is not None:
            self.model.load_state_dict(state["model"])
            self.model.load_optimizer_state_dict(state["optimizer"])
            if "model_buffer" in state:        # a checkpoint written before model_buffer.npz
                self.imagined.add(state["model_buffer"])
            else:
                self.imagined.load_from(checkpoint.file("model_buffer.npz"))
        self.real = ReplayBuffer.load(checkpoint.file("buffer.npz"))

    def advice(self, cfg: ExperimentConfig) -> str:
        return (f"Try a smaller learning_rate (the model's, now {cfg.learning_rate:g}) or sac_learning_rate "
                f"(now {cfg.sac_learning_rate:g}), whichever diverged, in a fresh run folder")

    def summary(self, row: dict[str, Any]) -> str:
        return (f"k={self.k}: eval_return {row['eval_return']:.2f} +- {row['eval_return_std']:.2f}, "
                f"env_steps {row['env_steps']}, {row['iter_seconds']:.0f} s")


__all__ = ["MBPO", "build_agent"]
