"""Speed of one SAC gradient step: the library's update against a plain implementation and the
machine's matmul limit, at MBPO's paper settings (batch 256, 2 x 256 ReLU networks).

Run: ``.venv/bin/python benchmarks/bench_sac.py`` (``make bench``). Takes about two minutes.
The update rate is the long pole of MBPO as the paper runs it: 40 updates per environment step,
4 million to 100k steps (issue 52), so a millisecond per update is 1.1 hours per run.

Variants, all timed in one process, interleaved in a new random order each round (medians):

* ``plain``: SAC as a first implementation writes it -- two ``nn.Sequential`` critics and their
  targets, a separate actor pass for s' and for s, one Adam per network (PyTorch's default
  ``foreach`` implementation). The reference the others are measured against.
* ``library``: :meth:`mbrl_lib.agents.sac.SACAgent.update` with the default config (fused
  critics as one batched matmul per layer, one actor pass for s and s').
* ``library, fused Adam``: the same with ``SACConfig(fused_adam=True)`` (one fused kernel per
  optimizer step instead of a handful of elementwise ops per parameter).
* ``library, oneDNN`` (and with the fused Adam too): ``SACConfig(linear_kernels="onednn")``, every
  matmul of the actor and the critics, forward and backward, on oneDNN's linear
  (:mod:`mbrl_lib.agents.onednn_linear`), where torch has oneDNN.
* ``matmul limit``: the update's matmul FLOPs (forward and backward of every network, counted
  below) at the rate the faster of ``torch.mm`` and oneDNN's linear reaches on a 256 x 256 x 256
  product on this machine: no implementation of the same update can beat it.

One thread (the lanes of a campaign run one thread each). Shapes: HalfCheetah-v5's 17-dim
observation and 6-dim action.
"""

from __future__ import annotations

import copy
import os
import random
import statistics
import time
from collections.abc import Callable

import torch
from torch import nn

from mbrl_lib.agents.sac import SACAgent, SACConfig, squashed_log_prob
from mbrl_lib.hardware import cpu_features, cpu_model

THREADS = 1
OBS, ACT, HIDDEN, BATCH = 17, 6, 256, 256
ROUNDS, INNER, WARMUP = 15, 10, 20


def interleaved(variants: dict[str, Callable[[], object]], rounds: int = ROUNDS) -> dict[str, float]:
    """Median seconds per call of each variant, the variants run in a fresh random order each round."""
    for fn in variants.values():
        for _ in range(WARMUP):
            fn()
    samples: dict[str, list[float]] = {name: [] for name in variants}
    rng = random.Random(0)
    for _ in range(rounds):
        for name in rng.sample(list(variants), len(variants)):
            fn = variants[name]
            t0 = time.perf_counter()
            for _ in range(INNER):
                fn()
            samples[name].append((time.perf_counter() - t0) / INNER)
    return {name: statistics.median(v) for name, v in samples.items()}


class PlainSAC:
    """SAC written the plain way (the reference): separate critics, separate passes, default Adam."""

    def __init__(self, seed: int = 0) -> None:
        torch.manual_seed(seed)

        def mlp(n_in: int, n_out: int) -> nn.Sequential:
            return nn.Sequential(nn.Linear(n_in, HIDDEN), nn.ReLU(), nn.Linear(HIDDEN, HIDDEN), nn.ReLU(),
                                 nn.Linear(HIDDEN, n_out))

        self.actor = mlp(OBS, 2 * ACT)
        self.q1, self.q2 = mlp(OBS + ACT, 1), mlp(OBS + ACT, 1)
        self.q1_targ, self.q2_targ = copy.deepcopy(self.q1), copy.deepcopy(self.q2)
        self.log_alpha = torch.zeros((), requires_grad=True)
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=3e-4)
        self.q_opt = torch.optim.Adam([*self.q1.parameters(), *self.q2.parameters()], lr=3e-4)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=3e-4)

    def sample(self, obs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        mean, raw = self.actor(obs).chunk(2, dim=-1)
        log_std = -5.0 + 3.5 * (torch.tanh(raw) + 1.0)
        u = mean + log_std.exp() * torch.randn_like(mean)
        return torch.tanh(u), squashed_log_prob(mean, log_std, u)

    def update(self, obs, act, rew, next_obs, term) -> None:
        alpha = self.log_alpha.detach().exp()
        with torch.no_grad():
            next_act, next_logp = self.sample(next_obs)
            x_next = torch.cat([next_obs, next_act], -1)
            q_next = torch.min(self.q1_targ(x_next), self.q2_targ(x_next)).squeeze(-1)
            y = rew + 0.99 * (1 - term) * (q_next - alpha * next_logp)
        x = torch.cat([obs, act], -1)
        q_loss = 0.5 * ((self.q1(x).squeeze(-1) - y) ** 2).mean() + 0.5 * ((self.q2(x).squeeze(-1) - y) ** 2).mean()
        self.q_opt.zero_grad()
        q_loss.backward()
        self.q_opt.step()

        new_act, logp = self.sample(obs)
        x_new = torch.cat([obs, new_act], -1)
        actor_loss = (alpha * logp - torch.min(self.q1(x_new), self.q2(x_new)).squeeze(-1)).mean()
        self.actor_opt.zero_grad()
        actor_loss.backward()
        self.actor_opt.step()
        alpha_loss = -(self.log_alpha * (logp.detach() - ACT)).mean()
        self.alpha_opt.zero_grad()
        alpha_loss.backward()
        self.alpha_opt.step()
        with torch.no_grad():
            for net, targ in ((self.q1, self.q1_targ), (self.q2, self.q2_targ)):
                for p, p_targ in zip(net.parameters(), targ.parameters(), strict=True):
                    p_targ.lerp_(p, 0.005)


def update_flops() -> float:
    """Matmul FLOPs of one SAC update (batch B), forward = 2 x MACs, backward = twice the forward.

    actor on s' and s (forward; backward on s); 2 target critics (forward); 2 critics (forward,
    backward for weights and inputs); 2 critics on (s, a~) (forward, backward for inputs only,
    about half of a full backward).
    """
    actor = 2 * BATCH * (OBS * HIDDEN + HIDDEN * HIDDEN + HIDDEN * 2 * ACT)
    critic = 2 * BATCH * ((OBS + ACT) * HIDDEN + HIDDEN * HIDDEN + HIDDEN)
    return (2 * actor + 2 * actor          # actor forward on s' and s, backward on s
            + 2 * critic                   # target critics
            + 2 * critic * 3               # critics: forward and full backward
            + 2 * critic * 2)              # critics on the actor's actions: forward, input backward


def mm_rate() -> float:
    """FLOP/s of the faster of torch.mm and oneDNN's linear on a 256 x 256 x 256 product (median
    of many calls) on this thread."""
    a, b = torch.randn(256, 256), torch.randn(256, 256)
    fns = [lambda: torch.mm(a, b)]
    if torch.backends.mkldnn.is_available():
        fns.append(lambda: torch.ops.mkldnn._linear_pointwise(a, b, None, "none", [], ""))
    best = float("inf")
    for fn in fns:
        times = []
        for _ in range(50):
            t0 = time.perf_counter()
            for _ in range(20):
                fn()
            times.append((time.perf_counter() - t0) / 20)
        best = min(best, statistics.median(times))
    return 2 * 256**3 / best


def main() -> None:
    torch.set_num_threads(THREADS)
    load_before = os.getloadavg()
    g = torch.Generator().manual_seed(0)
    batch = {"obs": torch.randn(BATCH, OBS, generator=g), "act": torch.rand(BATCH, ACT, generator=g) * 2 - 1,
             "rew": torch.randn(BATCH, generator=g), "next_obs": torch.randn(BATCH, OBS, generator=g),
             "terminated": torch.zeros(BATCH)}
    args = tuple(batch[k] for k in ("obs", "act", "rew", "next_obs", "terminated"))
    plain = PlainSAC()
    library = SACAgent(OBS, ACT, [-1.0] * ACT, [1.0] * ACT, SACConfig(), seed=0)
    fused = SACAgent(OBS, ACT, [-1.0] * ACT, [1.0] * ACT, SACConfig(fused_adam=True), seed=0)
    variants = {
        "plain": lambda: plain.update(*args),
        "library": lambda: library.update(batch),
        "library, fused Adam": lambda: fused.update(batch),
    }
    if torch.backends.mkldnn.is_available():
        onednn = SACAgent(OBS, ACT, [-1.0] * ACT, [1.0] * ACT, SACConfig(linear_kernels="onednn"), seed=0)
        both = SACAgent(OBS, ACT, [-1.0] * ACT, [1.0] * ACT, SACConfig(linear_kernels="onednn", fused_adam=True),
                        seed=0)
        variants["library, oneDNN"] = lambda: onednn.update(batch)
        variants["library, oneDNN, fused"] = lambda: both.update(batch)
    seconds = interleaved(variants)
    rate = mm_rate()
    limit = update_flops() / rate
    flags = " ".join(cpu_features()) or "no AVX2/AVX-512/AMX flags"
    print(f"{cpu_model()} [{flags}], torch {torch.__version__}, {THREADS} thread; "
          f"load average {load_before[0]:.2f} before, {os.getloadavg()[0]:.2f} after")
    print(f"one SAC update, batch {BATCH}, 2 x {HIDDEN} ReLU, obs {OBS}, act {ACT}: "
          f"{update_flops() / 1e9:.2f} GFLOP of matmuls; the faster of torch.mm and oneDNN at 256^3: {rate / 1e9:.0f} GFLOP/s")
    print(f"{'variant':<24}{'ms':>8}{'vs plain':>10}{'of limit':>10}{'h per 4M updates':>18}")
    for name, s in [*seconds.items(), ("matmul limit", limit)]:
        print(f"{name:<24}{s * 1e3:8.2f}{seconds['plain'] / s:9.2f}x{limit / s:9.0%}{s * 4e6 / 3600:18.1f}")


if __name__ == "__main__":
    main()
