"""Soft Actor-Critic (SAC), written to be read next to the paper.

Haarnoja et al. 2018, "Soft Actor-Critic Algorithms and Applications", arXiv:1812.05905.
The comments name the paper's objectives (rather than equation numbers, which differ
between the paper's versions and its ICML predecessor, arXiv:1801.01290):

* the soft state value (Section 4.1) ``V(s) = E_{a~pi}[Q(s, a) - alpha log pi(a|s)]``;
* the soft Bellman residual (Section 4.2), the critics' objective
  ``J_Q = E[1/2 (Q(s, a) - (r + gamma V_target(s')))^2]``;
* the reparameterization trick (Section 4.2) ``a = f(eps; s)``, ``eps ~ N(0, I)``;
* the policy objective (Section 4.2) ``J_pi = E_{s, eps}[alpha log pi(f(eps; s)|s) - Q(s, f(eps; s))]``;
* the temperature objective (Section 5, "Automating Entropy Adjustment")
  ``J(alpha) = E_{a~pi}[-alpha log pi(a|s) - alpha H_target]``;
* Appendix C ("Enforcing Action Bounds"): the log-likelihood of a tanh-squashed Gaussian,
  ``log pi(a|s) = log mu(u|s) - sum_i log(1 - tanh(u_i)^2)`` with ``a = tanh(u)``.

Two practical choices beyond the paper's basic algorithm, both described in its Section 6 ("Practical Algorithm"):
several critics with the minimum taken in the target (clipped double Q, from TD3), and target
critics that follow the critics by Polyak averaging with rate ``tau``.

Design notes:

* The N critics are ONE fused ensemble (:class:`QEnsemble`): weights of shape (N, in, out) and a
  batched matmul per layer, so two critics cost about as much as one wide network on a CPU.
* The actor works in the squashed space ``[-1, 1]^act_dim``; :class:`SACAgent` maps to and from
  the environment's bounds ``[low, high]`` with an affine map. Critics see normalized actions,
  the replay buffer and the environment see environment-scale actions. The log-probabilities
  (and so the entropy and its target ``-act_dim``) are those of the squashed action in
  ``[-1, 1]``; the affine map only adds the constant ``-sum log(scale)``, which changes no gradient.
* Terminal handling: ``terminated`` (a true end of the MDP) zeroes the bootstrap term;
  a time-limit truncation is not a termination and must be stored as ``terminated = False``.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from typing import Any

import numpy as np
import torch
from torch import Tensor, nn
from torch.nn import functional as F

from mbrl_lib.agents import onednn_linear
from mbrl_lib.data.batch import FIELDS, Batch

__all__ = ["SACConfig", "QEnsemble", "TanhGaussianActor", "SACAgent", "squashed_log_prob"]

_LOG_2 = math.log(2.0)
_LOG_SQRT_2PI = 0.5 * math.log(2.0 * math.pi)


@dataclass(frozen=True)
class SACConfig:
    """Hyper-parameters of :class:`SACAgent` (defaults follow the SAC paper's Table 1 where it has one)."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    """Widths of the hidden layers of the actor and of every critic (ReLU activations)."""

    actor_lr: float = 3e-4
    """Adam learning rate of the actor (policy) network."""

    critic_lr: float = 3e-4
    """Adam learning rate of the critic ensemble (one optimizer for all N critics)."""

    alpha_lr: float = 3e-4
    """Adam learning rate of ``log alpha`` when the temperature is learned."""

    discount: float = 0.99
    """Discount factor gamma of the soft Bellman backup, in [0, 1]."""

    tau: float = 0.005
    """Polyak rate of the target critics: ``target <- (1 - tau) target + tau critic``, in (0, 1]."""

    num_critics: int = 2
    """Number N of Q-networks (each with its own target network), >= 1."""

    backup: str = "min"
    """How the N target critics are combined in the target and in the actor's objective:
    ``"min"`` (clipped double Q) or ``"mean"``."""

    alpha: float = 1.0
    """The temperature: the fixed value if ``learn_alpha`` is False, else its initial value (> 0;
    a fixed temperature may also be 0, which turns SAC into a deterministic-target actor-critic)."""

    learn_alpha: bool = True
    """Learn ``alpha`` by minimizing the temperature objective toward ``target_entropy``; if False, keep it fixed."""

    target_entropy: float | None = None
    """Target entropy H_target of the squashed policy (nats); ``None`` means ``-act_dim``."""

    batch_size: int = 256
    """Transitions per SAC update; used by the callers that sample batches (e.g. MBPO)."""

    actor_update_every: int = 1
    """Update the actor (and alpha) on every k-th call of :meth:`SACAgent.update`."""

    target_update_every: int = 1
    """Polyak-update the target critics on every k-th call of :meth:`SACAgent.update`."""

    log_std_bounds: tuple[float, float] = (-5.0, 2.0)
    """Range of the actor's log standard deviation (softly enforced with a tanh)."""

    linear_kernels: str = "torch"
    """The matmuls of the actor and the critics, forward and backward: ``"torch"`` (PyTorch's
    own: MKL on CPU, a batched matmul for the fused critics) or ``"onednn"`` (oneDNN's linear,
    one call per critic, :mod:`mbrl_lib.agents.onednn_linear`; about 2x faster per product on AMD
    CPUs with AVX-512, where MKL runs its AVX2 code). The same function to float32 rounding;
    a run keeps the choice it started with."""

    fused_adam: bool = False
    """Step the three Adam optimizers with PyTorch's fused kernel (``Adam(fused=True)``): the same
    update rule in one kernel per step instead of several elementwise ops per parameter, faster
    when the networks are small (benchmarks/bench_sac.py). Its rounding differs from the default
    implementation's in the last bits, so a run keeps the choice it started with."""

    def __post_init__(self) -> None:
        # normalize list inputs (from YAML) to tuples so the frozen dataclass stays hashable
        object.__setattr__(self, "hidden_sizes", tuple(self.hidden_sizes))
        object.__setattr__(self, "log_std_bounds", tuple(self.log_std_bounds))
        if not self.hidden_sizes or not all(
            isinstance(h, (int, np.integer)) and h > 0 for h in self.hidden_sizes
        ):
            raise ValueError(
                f"SACConfig.hidden_sizes must be a non-empty sequence of positive ints, got {self.hidden_sizes!r}"
            )
        for name in ("actor_lr", "critic_lr", "alpha_lr"):
            value = getattr(self, name)
            if not value > 0:
                raise ValueError(f"SACConfig.{name} must be > 0, got {value!r}")
        if not 0.0 <= self.discount <= 1.0:
            raise ValueError(f"SACConfig.discount must be in [0, 1], got {self.discount!r}")
        if not 0.0 < self.tau <= 1.0:
            raise ValueError(f"SACConfig.tau must be in (0, 1], got {self.tau!r}")
        if not isinstance(self.num_critics, (int, np.integer)) or self.num_critics < 1:
            raise ValueError(f"SACConfig.num_critics must be an int >= 1, got {self.num_critics!r}")
        if self.backup not in ("min", "mean"):
            raise ValueError(f"SACConfig.backup must be 'min' or 'mean', got {self.backup!r}")
        if self.learn_alpha and not self.alpha > 0:
            raise ValueError(f"SACConfig.alpha must be > 0 when learn_alpha is True, got {self.alpha!r}")
        if not self.learn_alpha and not self.alpha >= 0:
            raise ValueError(f"SACConfig.alpha must be >= 0, got {self.alpha!r}")
        for name in ("batch_size", "actor_update_every", "target_update_every"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"SACConfig.{name} must be an int >= 1, got {value!r}")
        if self.linear_kernels not in ("torch", "onednn"):
            raise ValueError(f"SACConfig.linear_kernels must be 'torch' or 'onednn', got {self.linear_kernels!r}")
        if self.linear_kernels == "onednn" and not onednn_linear.available():
            raise ValueError("SACConfig.linear_kernels='onednn' needs a torch built with oneDNN (mkldnn); use 'torch'")
        if not isinstance(self.fused_adam, bool):
            raise ValueError(f"SACConfig.fused_adam must be true or false, got {self.fused_adam!r}")
        lo, hi = self.log_std_bounds
        if not lo < hi:
            raise ValueError(f"SACConfig.log_std_bounds must be (low, high) with low < high, got {self.log_std_bounds!r}")

    @classmethod
    def from_dict(cls, values: dict[str, Any]) -> SACConfig:
        """Build a config from a plain dict (e.g. a YAML section); unknown keys are an error."""
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(values) - known)
        if unknown:
            raise ValueError(f"SACConfig: unknown keys {unknown}; valid keys are {sorted(known)}")
        return cls(**values)


def _init_uniform_(tensor: Tensor, fan_in: int, generator: torch.Generator) -> None:
    """PyTorch's default Linear init, U(-1/sqrt(fan_in), 1/sqrt(fan_in)), from our own generator
    so that building an agent neither depends on nor disturbs the global random state."""
    bound = 1.0 / math.sqrt(fan_in)
    with torch.no_grad():
        tensor.uniform_(-bound, bound, generator=generator)


class QEnsemble(nn.Module):
    """N Q-networks fused into one module: layer l has weights (N, in_l, out_l).

    ``forward(x)`` with x (B, in_dim) (the same inputs for every critic) or (N, B, in_dim)
    returns Q-values of shape (N, B). One batched matmul per layer evaluates all N critics.
    """

    def __init__(self, num: int, in_dim: int, hidden_sizes: Sequence[int], generator: torch.Generator) -> None:
        super().__init__()
        self.num, self.in_dim = int(num), int(in_dim)
        sizes = [self.in_dim, *hidden_sizes, 1]
        self.weights = nn.ParameterList()
        self.biases = nn.ParameterList()
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            w = torch.empty(self.num, fan_in, fan_out)
            b = torch.empty(self.num, 1, fan_out)
            _init_uniform_(w, fan_in, generator)
            _init_uniform_(b, fan_in, generator)
            self.weights.append(nn.Parameter(w))
            self.biases.append(nn.Parameter(b))
        self.kernels = "torch"   # or "onednn": one oneDNN linear per critic and layer (SACConfig)

    def forward(self, x: Tensor, detach_params: bool = False) -> Tensor:
        """Q-values (N, B) of inputs x (B, in_dim) or (N, B, in_dim).

        ``detach_params=True`` evaluates the critics as constants: gradients flow to ``x`` only
        (used in the actor's objective, so no time is spent on weight gradients of the critics).
        """
        if x.dim() == 2:
            x = x.unsqueeze(0).expand(self.num, *x.shape)
        if x.dim() != 3 or x.shape[0] != self.num or x.shape[-1] != self.in_dim:
            raise ValueError(
                f"QEnsemble.forward: x must have shape (B, {self.in_dim}) or ({self.num}, B, {self.in_dim}), "
                f"got {tuple(x.shape)}"
            )
        if self.kernels == "onednn":
            return self._forward_onednn(x, detach_params)
        last = len(self.weights) - 1
        for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
            if detach_params:
                w, b = w.detach(), b.detach()
            x = torch.baddbmm(b, x, w)  # (N, B, out) = b + x @ w, all critics at once
            if i < last:
                x = F.relu(x, inplace=True)  # in place: baddbmm's backward does not need its output
        return x.squeeze(-1)

    def _forward_onednn(self, x: Tensor, detach_params: bool) -> Tensor:
        """:meth:`forward` with one oneDNN linear per critic and layer (x is (N, B, in))."""
        last = len(self.weights) - 1
        outs = []
        for e in range(self.num):
            h = x[e]
            for i, (w, b) in enumerate(zip(self.weights, self.biases, strict=True)):
                we, be = w[e], b[e, 0]
                if detach_params:
                    we, be = we.detach(), be.detach()
                h = onednn_linear.onednn_linear(h, we.t(), be)  # b + h @ w[e]
                if i < last:
                    h = F.relu(h)
            outs.append(h)
        return torch.stack(outs).squeeze(-1)


def squashed_log_prob(mean: Tensor, log_std: Tensor, u: Tensor) -> Tensor:
    """log pi(a|s) of ``a = tanh(u)``, ``u ~ N(mean, exp(log_std)^2)`` (diagonal), summed over the last axis.

    Appendix C of the paper: ``log pi(a|s) = log mu(u|s) - sum_i log(1 - tanh(u_i)^2)``.
    ``log(1 - tanh(u)^2)`` is computed as ``2 (log 2 - u - softplus(-2u))``, an identity that
    stays finite where ``1 - tanh(u)^2`` rounds to 0 (|u| larger than about 9 in float32).
    Shapes: mean, log_std, u (..., act_dim) -> (...).
    """
    z = (u - mean) * torch.exp(-log_std)
    gaussian = (-0.5 * z.pow(2) - log_std - _LOG_SQRT_2PI).sum(-1)  # log mu(u|s)
    log_det = (2.0 * (_LOG_2 - u - F.softplus(-2.0 * u))).sum(-1)  # sum_i log(1 - tanh(u_i)^2)
    return gaussian - log_det


class TanhGaussianActor(nn.Module):
    """The policy pi(a|s): an MLP giving the mean and log-std of a Gaussian over u, and ``a = tanh(u)``.

    Actions are in [-1, 1]^act_dim; :class:`SACAgent` rescales them to the environment's bounds.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        hidden_sizes: Sequence[int],
        log_std_bounds: tuple[float, float],
        generator: torch.Generator,
    ) -> None:
        super().__init__()
        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.log_std_min, self.log_std_max = (float(v) for v in log_std_bounds)
        layers: list[nn.Module] = []
        sizes = [self.obs_dim, *hidden_sizes]
        for fan_in, fan_out in zip(sizes[:-1], sizes[1:], strict=True):
            layers += [nn.Linear(fan_in, fan_out), nn.ReLU()]
        layers.append(nn.Linear(sizes[-1], 2 * self.act_dim))
        self.net = nn.Sequential(*layers)
        self.kernels = "torch"   # or "onednn": the linears on oneDNN (SACConfig.linear_kernels)
        for module in self.net:
            if isinstance(module, nn.Linear):
                _init_uniform_(module.weight, module.in_features, generator)
                _init_uniform_(module.bias, module.in_features, generator)

    def distribution(self, obs: Tensor) -> tuple[Tensor, Tensor]:
        """Mean and log-std of the pre-squash Gaussian, each (..., act_dim), for obs (..., obs_dim)."""
        if self.kernels == "onednn":
            h = obs.reshape(-1, self.obs_dim)
            for module in self.net:
                h = onednn_linear.onednn_linear(h, module.weight, module.bias) if isinstance(module, nn.Linear) else module(h)
            out = h.reshape(*obs.shape[:-1], 2 * self.act_dim)
        else:
            out = self.net(obs)
        mean, raw = out.chunk(2, dim=-1)
        # soft clamp: keeps gradients alive at the bounds, unlike a hard clamp
        log_std = self.log_std_min + 0.5 * (self.log_std_max - self.log_std_min) * (torch.tanh(raw) + 1.0)
        return mean, log_std

    def sample(self, obs: Tensor, generator: torch.Generator | None = None) -> tuple[Tensor, Tensor]:
        """A reparameterized action (..., act_dim) in [-1, 1] and its log-probability (...).

        The reparameterization trick: ``u = mean + std * eps`` with ``eps ~ N(0, I)``, so gradients flow through the
        sample into the actor's parameters; ``a = tanh(u)``.
        """
        mean, log_std = self.distribution(obs)
        eps = torch.randn(mean.shape, generator=generator, device=mean.device, dtype=mean.dtype)
        u = mean + torch.exp(log_std) * eps
        return torch.tanh(u), squashed_log_prob(mean, log_std, u)

    def deterministic(self, obs: Tensor) -> Tensor:
        """The squashed mean action ``tanh(mean)`` (..., act_dim), used for evaluation."""
        mean, _ = self.distribution(obs)
        return torch.tanh(mean)


class SACAgent:
    """Soft Actor-Critic with N fused critics, target critics, and a fixed or learned temperature.

    Args:
        obs_dim, act_dim: sizes of observations and actions.
        act_low, act_high: the environment's action bounds, each of length act_dim (finite,
            low < high); actions returned by :meth:`act` lie in ``[act_low, act_high]``.
        config: hyper-parameters (:class:`SACConfig`; default if None).
        device: torch device of the networks and of the tensors :meth:`update` works on.
        seed: seeds the initial weights and the actor's sampling noise (own generators;
            the global torch random state is neither used nor changed).

    Example:
        >>> agent = SACAgent(3, 1, [-2.0], [2.0], SACConfig(hidden_sizes=(32, 32)), seed=0)
        >>> agent.act(np.zeros((4, 3), np.float32)).shape
        (4, 1)
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        act_low: Sequence[float] | np.ndarray,
        act_high: Sequence[float] | np.ndarray,
        config: SACConfig | None = None,
        device: str | torch.device = "cpu",
        seed: int = 0,
    ) -> None:
        for name, value in (("obs_dim", obs_dim), ("act_dim", act_dim)):
            if not isinstance(value, (int, np.integer)) or value < 1:
                raise ValueError(f"SACAgent: {name} must be a positive int, got {value!r}")
        if config is None:
            config = SACConfig()
        if not isinstance(config, SACConfig):
            raise TypeError(f"SACAgent: config must be a SACConfig, got {type(config).__name__}")
        low = np.asarray(act_low, dtype=np.float64).reshape(-1)
        high = np.asarray(act_high, dtype=np.float64).reshape(-1)
        if low.shape != (act_dim,) or high.shape != (act_dim,):
            raise ValueError(
                f"SACAgent: act_low and act_high must have {act_dim} entries, got {low.shape[0]} and {high.shape[0]}"
            )
        if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high)) and np.all(low < high)):
            raise ValueError(f"SACAgent: need finite bounds with act_low < act_high, got {low} and {high}")

        self.obs_dim, self.act_dim = int(obs_dim), int(act_dim)
        self.config = config
        self.device = torch.device(device)
        if config.linear_kernels == "onednn" and self.device.type != "cpu":
            raise ValueError(f"SACAgent: linear_kernels='onednn' runs on CPU only, not on {self.device}; use 'torch'")
        self.seed = int(seed)
        self.target_entropy = float(-act_dim if config.target_entropy is None else config.target_entropy)

        init_gen = torch.Generator().manual_seed(self.seed)
        self.actor = TanhGaussianActor(obs_dim, act_dim, config.hidden_sizes, config.log_std_bounds, init_gen)
        self.critic = QEnsemble(config.num_critics, obs_dim + act_dim, config.hidden_sizes, init_gen)
        self.target_critic = QEnsemble(config.num_critics, obs_dim + act_dim, config.hidden_sizes, init_gen)
        self.target_critic.load_state_dict(self.critic.state_dict())  # targets start equal to the critics
        self.target_critic.requires_grad_(False)
        self.actor.kernels = self.critic.kernels = self.target_critic.kernels = config.linear_kernels
        self.actor.to(self.device)
        self.critic.to(self.device)
        self.target_critic.to(self.device)
        # learn log(alpha): keeps alpha > 0 and makes the step size relative to alpha's scale
        self.log_alpha = torch.tensor(
            math.log(config.alpha) if config.alpha > 0 else -math.inf, device=self.device
        ).requires_grad_(config.learn_alpha)

        adam = {"fused": True} if config.fused_adam else {}
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=config.actor_lr, **adam)
        self.critic_optimizer = torch.optim.Adam(self.critic.parameters(), lr=config.critic_lr, **adam)
        self.alpha_optimizer = (
            torch.optim.Adam([self.log_alpha], lr=config.alpha_lr, **adam) if config.learn_alpha else None
        )
        self.generator = torch.Generator(device=self.device).manual_seed(self.seed + 1)

        # affine map between the squashed space [-1, 1] and the environment's bounds
        self.act_low = torch.as_tensor(low, dtype=torch.float32, device=self.device)
        self.act_high = torch.as_tensor(high, dtype=torch.float32, device=self.device)
        self._act_center = (self.act_high + self.act_low) / 2
        self._act_scale = (self.act_high - self.act_low) / 2
        self.num_updates = 0
        self._last_actor_metrics = (float("nan"), float("nan"))  # (actor_loss, entropy)

    # ------------------------------------------------------------------ acting
    @property
    def alpha(self) -> float:
        """The current temperature."""
        return float(self.log_alpha.detach().exp())

    def scale_action(self, squashed: Tensor) -> Tensor:
        """Map actions (..., act_dim) from [-1, 1] to [act_low, act_high]."""
        return self._act_center + self._act_scale * squashed

    def unscale_action(self, action: Tensor) -> Tensor:
        """Map environment actions (..., act_dim) from [act_low, act_high] to [-1, 1]."""
        return (action - self._act_center) / self._act_scale

    @torch.no_grad()
    def act_tensor(self, obs: Tensor, deterministic: bool = False) -> Tensor:
        """Environment-scale actions (..., act_dim) for observations (..., obs_dim) (torch in, torch out)."""
        obs = torch.as_tensor(obs, dtype=torch.float32, device=self.device)
        if obs.shape[-1] != self.obs_dim:
            raise ValueError(f"SACAgent.act: obs must end in obs_dim={self.obs_dim}, got shape {tuple(obs.shape)}")
        if deterministic:
            squashed = self.actor.deterministic(obs)
        else:
            squashed, _ = self.actor.sample(obs, self.generator)
        # clamp: float rounding of center + scale * tanh(u) may step a hair outside the bounds
        return torch.minimum(torch.maximum(self.scale_action(squashed), self.act_low), self.act_high)

    def act(self, obs: np.ndarray, deterministic: bool = False) -> np.ndarray:
        """Actions (n, act_dim) float32 within the bounds for observations (n, obs_dim) (numpy)."""
        obs = np.asarray(obs)
        if obs.ndim not in (1, 2):
            raise ValueError(f"SACAgent.act: obs must have shape (n, {self.obs_dim}), got {obs.shape}")
        return self.act_tensor(torch.from_numpy(obs.astype(np.float32, copy=False)), deterministic).cpu().numpy()

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        """The stochastic policy as a callable, so the agent can drive ``collect_episodes``."""
        return self.act(obs)

    # ------------------------------------------------------------------ learning
    def _unpack(self, batch: Mapping[str, Any]) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
        batch = Batch.of(batch, "SACAgent: batch")
        obs, act, rew, next_obs, term = (torch.as_tensor(batch[k], device=self.device) for k in FIELDS)
        n = obs.shape[0]
        if obs.shape != (n, self.obs_dim) or next_obs.shape != (n, self.obs_dim):
            raise ValueError(
                f"SACAgent: obs and next_obs must have shape (B, {self.obs_dim}), got "
                f"{tuple(obs.shape)} and {tuple(next_obs.shape)}"
            )
        if act.shape != (n, self.act_dim):
            raise ValueError(f"SACAgent: act must have shape ({n}, {self.act_dim}), got {tuple(act.shape)}")
        if rew.numel() != n or term.numel() != n:
            raise ValueError(
                f"SACAgent: rew and terminated must have {n} entries, got shapes {tuple(rew.shape)} and {tuple(term.shape)}"
            )
        return (
            obs.float(),
            act.float(),
            rew.reshape(n).float(),
            next_obs.float(),
            term.reshape(n).float(),
        )

    def _reduce(self, q: Tensor) -> Tensor:
        """Combine the critics' values (N, B) -> (B,) by ``config.backup`` (min = clipped double Q)."""
        return q.min(dim=0).values if self.config.backup == "min" else q.mean(dim=0)

    def _target(self, rew: Tensor, term: Tensor, next_obs: Tensor, next_act: Tensor, next_logp: Tensor) -> Tensor:
        """Soft Bellman target y (B,) from a' ~ pi(.|s') (squashed) and its log-probability."""
        q_next = self._reduce(self.target_critic(torch.cat([next_obs, next_act], dim=-1)))
        v_next = q_next - self.log_alpha.detach().exp() * next_logp  # the soft state value, one sample a'
        return rew + self.config.discount * (1.0 - term) * v_next  # the soft Bellman target; 0 bootstrap at termination

    @torch.no_grad()
    def critic_target(self, batch: dict[str, Tensor]) -> Tensor:
        """The critics' regression target (B,), ``r + gamma (1 - terminated) (Q_targ(s', a') - alpha log pi(a'|s'))``.

        ``Q_targ`` is the min (or mean, per ``config.backup``) over the N target critics and
        ``a' ~ pi(.|s')`` is drawn with the agent's generator (so a call advances it).
        """
        _, _, rew, next_obs, term = self._unpack(batch)
        next_act, next_logp = self.actor.sample(next_obs, self.generator)
        return self._target(rew, term, next_obs, next_act, next_logp)

    def update(self, batch: Batch | Mapping[str, Any]) -> dict[str, float]:
        """One SAC gradient step on a batch: critics, then (every ``actor_update_every``) actor and alpha.

        Args:
            batch: a :class:`~mbrl_lib.data.Batch` (or a mapping with its fields) of tensors or
                arrays: obs (B, obs_dim), act (B, act_dim) in environment scale, rew (B,),
                next_obs (B, obs_dim), terminated (B,) bool or float.

        Returns:
            floats ``critic_loss`` (the soft Bellman residual summed over the N critics),
            ``actor_loss`` (the policy objective),
            ``alpha`` (the value used in this step),
            ``entropy`` (``-mean log pi`` of fresh actions), ``q_mean`` (mean of the critics'
            Q(s, a) over batch and critics), ``target_mean``. On steps without an actor
            update, ``actor_loss`` and ``entropy`` repeat the last measured values.
        """
        cfg = self.config
        obs, act, rew, next_obs, term = self._unpack(batch)
        n = obs.shape[0]
        update_actor = self.num_updates % cfg.actor_update_every == 0
        alpha = self.log_alpha.detach().exp()

        # One actor pass for s and s' together: a' ~ pi(.|s') for the target (no gradient) and
        # a~ ~ pi(.|s) for the actor's objective (with gradient). The actor's weights do not change
        # before its own step, so computing both now is exact and saves a forward pass.
        if update_actor:
            both_act, both_logp = self.actor.sample(torch.cat([obs, next_obs]), self.generator)
            new_act, new_logp = both_act[:n], both_logp[:n]
            next_act, next_logp = both_act[n:].detach(), both_logp[n:].detach()
        else:
            with torch.no_grad():
                next_act, next_logp = self.actor.sample(next_obs, self.generator)

        # --- critics: the soft Bellman residual J_Q = E[1/2 (Q_i(s, a) - y)^2] for every critic i
        with torch.no_grad():
            y = self._target(rew, term, next_obs, next_act, next_logp)
        q = self.critic(torch.cat([obs, self.unscale_action(act)], dim=-1))  # (N, B)
        # summed over critics: each critic's parameters get exactly their own loss's gradient
        critic_loss = 0.5 * (q - y).pow(2).mean(dim=1).sum()
        self.critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_optimizer.step()

        if update_actor:
            # --- actor: the policy objective J_pi, with the just-updated critics held fixed
            q_new = self._reduce(self.critic(torch.cat([obs, new_act], dim=-1), detach_params=True))
            actor_loss = (alpha * new_logp - q_new).mean()
            self.actor_optimizer.zero_grad(set_to_none=True)
            actor_loss.backward()
            self.actor_optimizer.step()
            entropy = -new_logp.detach().mean()
            # --- temperature: the temperature objective J(alpha) = E[-alpha (log pi(a|s) + H_target)], taken in
            # log alpha: d/d(log alpha) = entropy - H_target, so alpha falls while the entropy is
            # above its target and rises while it is below.
            if self.alpha_optimizer is not None:
                alpha_loss = -(self.log_alpha * (new_logp.detach() + self.target_entropy)).mean()
                self.alpha_optimizer.zero_grad(set_to_none=True)
                alpha_loss.backward()
                self.alpha_optimizer.step()
            self._last_actor_metrics = (actor_loss.detach(), entropy)

        if self.num_updates % cfg.target_update_every == 0:
            self.soft_update_targets()
        self.num_updates += 1

        actor_loss_v, entropy_v = self._last_actor_metrics
        values = torch.stack(
            [
                critic_loss.detach(),
                torch.as_tensor(actor_loss_v, device=self.device, dtype=torch.float32),
                alpha.float(),
                torch.as_tensor(entropy_v, device=self.device, dtype=torch.float32),
                q.detach().mean(),
                y.mean(),
            ]
        ).tolist()  # one device sync for all metrics
        keys = ("critic_loss", "actor_loss", "alpha", "entropy", "q_mean", "target_mean")
        metrics = dict(zip(keys, values, strict=True))
        if isinstance(actor_loss_v, float):   # no actor step yet (after a resume, say): nothing to report
            del metrics["actor_loss"], metrics["entropy"]
        return metrics

    @torch.no_grad()
    def soft_update_targets(self, tau: float | None = None) -> None:
        """Polyak averaging of the target critics: ``target <- (1 - tau) target + tau critic``."""
        tau = self.config.tau if tau is None else float(tau)
        for p_targ, p in zip(self.target_critic.parameters(), self.critic.parameters(), strict=True):
            p_targ.lerp_(p, tau)

    # ------------------------------------------------------------------ checkpoints
    def state_dict(self) -> dict[str, Any]:
        """Everything needed to resume training: networks, optimizers, temperature, RNG state, step count."""
        return {
            "config": asdict(self.config),
            "obs_dim": self.obs_dim,
            "act_dim": self.act_dim,
            "actor": self.actor.state_dict(),
            "critic": self.critic.state_dict(),
            "target_critic": self.target_critic.state_dict(),
            "log_alpha": self.log_alpha.detach().clone(),
            "actor_optimizer": self.actor_optimizer.state_dict(),
            "critic_optimizer": self.critic_optimizer.state_dict(),
            "alpha_optimizer": None if self.alpha_optimizer is None else self.alpha_optimizer.state_dict(),
            "generator": self.generator.get_state(),
            "num_updates": self.num_updates,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore what :meth:`state_dict` saved (the agent must have the same sizes and config)."""
        if (state["obs_dim"], state["act_dim"]) != (self.obs_dim, self.act_dim):
            raise ValueError(
                f"SACAgent.load_state_dict: checkpoint has obs_dim, act_dim = {state['obs_dim']}, "
                f"{state['act_dim']}, this agent {self.obs_dim}, {self.act_dim}"
            )
        if SACConfig(**state["config"]) != self.config:
            raise ValueError(
                f"SACAgent.load_state_dict: checkpoint config {state['config']} differs from this agent's "
                f"{asdict(self.config)}"
            )
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.target_critic.load_state_dict(state["target_critic"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
        # deep copies: Optimizer.load_state_dict keeps same-device tensors as they are, so loading
        # a live agent's state_dict would otherwise share (and later corrupt) its Adam moments
        self.actor_optimizer.load_state_dict(copy.deepcopy(state["actor_optimizer"]))
        self.critic_optimizer.load_state_dict(copy.deepcopy(state["critic_optimizer"]))
        if self.alpha_optimizer is not None:
            self.alpha_optimizer.load_state_dict(copy.deepcopy(state["alpha_optimizer"]))
        self.generator.set_state(state["generator"].cpu())
        self.num_updates = int(state["num_updates"])
