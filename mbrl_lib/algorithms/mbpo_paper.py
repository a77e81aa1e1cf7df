"""MBPO as its paper runs it (Janner et al. 2019, Algorithm 2 and its released configuration),
step by step, on top of the same pieces as the homework's :mod:`mbrl_lib.algorithms.mbpo`.

An iteration is an *epoch* of ``batch_size`` real steps (the paper: 1,000)::

    epoch 0: initial_batch_size steps of uniformly random actions into D_env; train the model
    epoch e > 0, for each of its real steps t:
        if t % model_train_every == 0:
            train the ensemble on D_env: a held-out split (model_holdout_fraction, at most
              model_holdout_max rows), one pass over the rest per epoch, each member keeping
              its best held-out weights, stopped after model_patience passes without a member
              improving by more than model_min_improvement; the model_num_elites best members
              are the elites
            k <- the rollout length of epoch e (constant, or MBPO's linear schedule)
            branch mbpo_rollouts_per_train rollouts of k steps from states of D_env: a random
              elite per rollout and step, next states sampled from its Gaussian, actions from
              the current actor; into D_model, which keeps the last mbpo_model_retain_epochs
              epochs' rollouts
        one real step with the current (stochastic) actor into D_env
        sac_updates_per_step SAC updates, each on a batch of sac_batch_size transitions of which
          a share mbpo_real_ratio is real and the rest model data
    evaluate the deterministic actor on num_eval_trajectories fresh episodes; log; checkpoint

With ``mbpo_rollout_length: 0`` no model is built or trained and every batch is real: the
paper's model-free baseline, SAC with ``sac_updates_per_step: 1``.

Where this differs from the paper's code, and why:

* The reward of a model transition comes from the task's batched reward function
  (:mod:`mbrl_lib.envs.gymnasium_tasks`; for HalfCheetah-v5 the velocity term is estimated from
  the observation) instead of a reward head of the model.
* An epoch starts fresh episodes: at an epoch boundary the running episode is cut. With the
  cheetah's 1,000-step episodes and 1,000-step epochs (and 5,000 initial steps) no episode is cut.
  It keeps every checkpoint at a boundary where no environment state needs saving.
* The model's training pass is bounded by ``model_max_epochs`` rather than by wall time.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
from tqdm.auto import tqdm

from mbrl_lib.agents.mbpo import branch_rollouts, mixed_batch
from mbrl_lib.algorithms.base import Algorithm, CheckpointView
from mbrl_lib.algorithms.episodes import evaluate, make_env, metrics_row, model_errors_on
from mbrl_lib.algorithms.mbpo import _StochasticActor, build_agent
from mbrl_lib.algorithms.model_fit import build_model
from mbrl_lib.algorithms.seeding import stream_seed, torch_generator
from mbrl_lib.clock import Stopwatch
from mbrl_lib.configs import ExperimentConfig
from mbrl_lib.data import ModelReplayBuffer, RandomPolicy, ReplayBuffer, collect_episodes, storage
from mbrl_lib.envs import get_task
from mbrl_lib.errors import NumericalError


def rollout_length(cfg: ExperimentConfig, epoch: int) -> int:
    """k at ``epoch``: ``mbpo_rollout_length``, or MBPO's schedule, rising linearly from it at
    ``mbpo_rollout_ramp_start`` to ``mbpo_rollout_length_max`` at ``mbpo_rollout_ramp_end``
    (rounded down, as the paper's code does).

    >>> from mbrl_lib.configs import ExperimentConfig
    >>> cfg = ExperimentConfig(mbpo_rollout_length=1, mbpo_rollout_length_max=15,
    ...                        mbpo_rollout_ramp_start=20, mbpo_rollout_ramp_end=100)
    >>> [rollout_length(cfg, e) for e in (0, 20, 60, 100, 150)]
    [1, 1, 8, 15, 15]
    """
    k0, k1 = cfg.mbpo_rollout_length, cfg.mbpo_rollout_length_max
    if k1 is None:
        return k0
    a, b = cfg.mbpo_rollout_ramp_start, cfg.mbpo_rollout_ramp_end
    share = min(max((epoch - a) / (b - a), 0.0), 1.0)
    return int(k0 + share * (k1 - k0))


def model_buffer_capacity(cfg: ExperimentConfig, k: int) -> int:
    """Model transitions of ``mbpo_model_retain_epochs`` epochs at rollout length k: the
    rollouts branched per epoch (one batch per ``model_train_every`` real steps) times k."""
    batches_per_epoch = cfg.batch_size // cfg.model_train_every
    return max(1, cfg.mbpo_model_retain_epochs * batches_per_epoch * cfg.mbpo_rollouts_per_train * k)


class MBPOPaper(Algorithm):
    """The module docstring's loop; :meth:`iteration` is one epoch."""

    def __init__(self, cfg: ExperimentConfig, device: torch.device) -> None:
        self.cfg, self.device = cfg, device
        self.task = task = get_task(cfg.env_id)
        self.uses_model = cfg.mbpo_rollout_length > 0 or (cfg.mbpo_rollout_length_max or 0) > 0
        self.model = build_model(cfg, task.obs_dim, task.act_dim, device) if self.uses_model else None
        self.agent = build_agent(cfg, task, device)
        capacity = cfg.initial_batch_size + cfg.batch_size * cfg.num_iters + 10_000
        self.real = ReplayBuffer(task.obs_dim, task.act_dim, capacity)
        k = max(1, rollout_length(cfg, 0))
        self.imagined = (ModelReplayBuffer(task.obs_dim, task.act_dim, model_buffer_capacity(cfg, k), device)
                         if self.uses_model else None)
        self.env_steps = 0
        self.last_fit: dict[str, float] = {}
        # the model's training loss, one entry per pass over the data (the mean of its steps) at
        # the gradient step that ends it: (iteration, global step, loss); per step it would be
        # millions of rows by 100,000 real steps
        self.losses: list[tuple[int, int, float]] = []
        self.model_steps = 0

    # ------------------------------------------------------------------ the model
    def train_model(self, it: int, t: int) -> None:
        """Fit the ensemble on all real data with held-out early stopping; choose the elites."""
        cfg, model, data = self.cfg, self.model, self.real.all()
        model.update_normalizer(data["obs"], data["act"], data["next_obs"])
        n = len(self.real)
        n_val = min(int(round(cfg.model_holdout_fraction * n)), cfg.model_holdout_max)
        per_pass = -(-(n - n_val) // cfg.train_batch_size)
        fit = model.train_steps(
            data, num_steps=0, epochs=cfg.model_max_epochs, batch_size=cfg.train_batch_size,
            generator=stream_seed(cfg.seed, it, "model", t), val_fraction=cfg.model_holdout_fraction,
            val_max_rows=cfg.model_holdout_max, patience=cfg.model_patience, eval_every=per_pass,
            early_stopping="member", min_improvement=cfg.model_min_improvement)
        for start in range(0, fit.num_steps, per_pass):
            chunk = fit.losses[start:start + per_pass]
            self.losses.append((it, self.model_steps + start + len(chunk), float(np.mean(chunk))))
        self.model_steps += fit.num_steps
        if cfg.model_num_elites is not None:
            model.select_elites(cfg.model_num_elites, fit.member_best_val_losses)
        elites = model.elite_indices
        self.last_fit = dict(
            model_epochs=fit.num_steps / per_pass, dynamics_loss=float(np.mean(fit.losses[-per_pass:])),
            model_holdout_loss=float(np.mean([fit.member_best_val_losses[i] for i in elites])))

    def branch(self, it: int, t: int, gen: torch.Generator) -> None:
        """One batch of model rollouts from real start states into the model buffer."""
        cfg, k = self.cfg, rollout_length(self.cfg, it)
        if k == 0:
            return
        self.imagined.resize(model_buffer_capacity(cfg, k))
        rng = np.random.default_rng(stream_seed(cfg.seed, it, "branch", t))
        start = torch.as_tensor(self.real.sample(cfg.mbpo_rollouts_per_train, rng)["obs"], device=self.device)
        with torch.no_grad():
            self.imagined.add(branch_rollouts(self.model, self.task, self.agent.act_tensor, start, k, gen,
                                              sample=True, member="random"))

    # ------------------------------------------------------------------ one epoch
    def iteration(self, it: int, clock: Stopwatch) -> dict[str, Any]:
        cfg, agent, real, imagined = self.cfg, self.agent, self.real, self.imagined
        gen = torch_generator(stream_seed(cfg.seed, it, "agent"), self.device)
        rng = np.random.default_rng(stream_seed(cfg.seed, it, "agent"))
        sac_metrics: dict[str, list[float]] = {}
        returns: list[float] = []
        if it == 0:
            # -- random data, then the first model
            env = make_env(cfg, cfg.num_envs)
            try:
                res = collect_episodes(env, RandomPolicy(env.single_action_space, seed=stream_seed(cfg.seed, 0, "collect")),
                                       num_steps=cfg.initial_batch_size, seed=stream_seed(cfg.seed, 0, "collect"),
                                       progress=cfg.progress, desc="iter 0 random")
            finally:
                env.close()
            real.add_trajectory(res.transitions)
            self.env_steps += res.num_steps
            returns = list(res.episode_returns)
            if self.uses_model:
                self.train_model(it, 0)
        else:
            env = make_env(cfg, 1)
            try:
                obs, _ = env.reset(seed=stream_seed(cfg.seed, it, "collect"))
                episode_return = 0.0
                bar = tqdm(range(cfg.batch_size), desc=f"iter {it}", leave=False, disable=not cfg.progress)
                for t in bar:
                    if self.uses_model and t % cfg.model_train_every == 0:
                        self.train_model(it, t)
                        self.branch(it, t, gen)
                    # -- one real step with the current actor
                    act = agent.act(obs, deterministic=False).astype(np.float32)
                    next_obs, rew, terminated, truncated, info = env.step(act)
                    done = bool(terminated[0] or truncated[0])
                    real_next = np.asarray(info["final_obs"][0], dtype=np.float32)[None] if done else next_obs
                    real.add({"obs": obs, "act": act, "rew": rew.astype(np.float32),
                              "next_obs": np.asarray(real_next, dtype=np.float32),
                              "terminated": terminated.astype(bool)})
                    self.env_steps += 1
                    episode_return += float(rew[0])
                    if done:
                        returns.append(episode_return)
                        episode_return = 0.0
                    obs = next_obs
                    # -- SAC updates on real and model data
                    for _ in range(cfg.sac_updates_per_step):
                        ratio = 1.0 if imagined is None or len(imagined) == 0 else cfg.mbpo_real_ratio
                        batch = mixed_batch(real, imagined, cfg.sac_batch_size, ratio, rng, gen, device=self.device)
                        for key, value in agent.update(batch).items():
                            if not np.isfinite(value):
                                raise NumericalError(f"SAC diverged at real step {t + 1} of epoch {it} ({key} = {value})")
                            sac_metrics.setdefault(key, []).append(value)
            finally:
                env.close()
        # -- evaluate the deterministic actor
        ev = evaluate(cfg, _StochasticActor(agent, deterministic=True), it, cfg.progress)
        k = rollout_length(cfg, it)
        one_step, k_step = (model_errors_on(self.model, ev.trajectories, max(k, 1)) if self.model is not None
                            else (float("nan"), float("nan")))
        return metrics_row(
            eval_return=ev.mean, eval_return_std=ev.std, eval_return_min=ev.min, eval_return_max=ev.max,
            eval_ep_len=ev.mean_len, train_return=float(np.mean(returns)) if returns else float("nan"),
            buffer_size=len(real), model_buffer_size=0 if imagined is None else len(imagined),
            rollout_length=k, model_elites=len(self.model.elite_indices) if self.model is not None else 0,
            dynamics_loss=self.last_fit.get("dynamics_loss", float("nan")),
            model_holdout_loss=self.last_fit.get("model_holdout_loss", float("nan")),
            model_epochs=self.last_fit.get("model_epochs", float("nan")),
            model_error_1step=one_step, model_error_kstep=k_step,
            # the last 1,000 updates' means; NaN in epoch 0, which makes none (every row has the
            # same columns)
            **{f"sac_{key}": float(np.mean(sac_metrics[key][-1000:])) if key in sac_metrics else float("nan")
               for key in ("critic_loss", "actor_loss", "alpha", "entropy", "q_mean", "target_mean")},
        )

    # ------------------------------------------------------------------ checkpoints
    def state(self) -> dict[str, Any]:
        state: dict[str, Any] = {"agent": self.agent.state_dict(), "env_steps": self.env_steps,
                                 "last_fit": dict(self.last_fit), "model_steps": self.model_steps}
        if self.model is not None:
            state.update(model=self.model.state_dict(), optimizer=self.model.optimizer_state_dict())
        return state

    def buffers(self) -> dict[str, Any]:
        return {"buffer": self.real, **({"model_buffer": self.imagined} if self.imagined is not None else {})}

    def restore(self, checkpoint: CheckpointView) -> None:
        state = checkpoint.state
        self.agent.load_state_dict(state["agent"])
        self.env_steps, self.last_fit = int(state["env_steps"]), dict(state["last_fit"])
        self.model_steps = int(state["model_steps"])
        if self.model is not None:
            self.model.load_state_dict(state["model"])
            self.model.load_optimizer_state_dict(state["optimizer"])
            path = checkpoint.file("model_buffer.npz")
            _, meta = storage.read(path)
            self.imagined.resize(int(meta[2]))      # the capacity of the epoch it was saved in
            self.imagined.clear()
            self.imagined.load_from(path)
        self.real = ReplayBuffer.load(checkpoint.file("buffer.npz"))

    def advice(self, cfg: ExperimentConfig) -> str:
        return (f"Try a smaller sac_learning_rate (now {cfg.sac_learning_rate:g}) or learning_rate (the model's, "
                f"now {cfg.learning_rate:g}), whichever diverged, in a fresh run folder")

    def summary(self, row: dict[str, Any]) -> str:
        return (f"k={row['rollout_length']}: eval_return {row['eval_return']:.2f} +- {row['eval_return_std']:.2f}, "
                f"env_steps {row['env_steps']}, {row['iter_seconds']:.0f} s")


__all__ = ["MBPOPaper", "model_buffer_capacity", "rollout_length"]
