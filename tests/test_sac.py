"""Tests of the SAC agent: squashed log-probabilities, backups, temperature, targets, learning."""

from __future__ import annotations

import copy
import dataclasses
import io
import math

import numpy as np
import pytest
import torch
from torch.distributions import Normal, TransformedDistribution
from torch.distributions.transforms import TanhTransform

from mbrl_lib.agents import QEnsemble, SACAgent, SACConfig, squashed_log_prob

SMALL = SACConfig(hidden_sizes=(32, 32), batch_size=64)


def random_batch(obs_dim: int, act_dim: int, n: int = 64, seed: int = 0, low=-1.0, high=1.0) -> dict:
    g = torch.Generator().manual_seed(seed)
    low_t, high_t = torch.as_tensor(low).float(), torch.as_tensor(high).float()
    return {
        "obs": torch.randn(n, obs_dim, generator=g),
        "act": low_t + (high_t - low_t) * torch.rand(n, act_dim, generator=g),
        "rew": torch.randn(n, generator=g),
        "next_obs": torch.randn(n, obs_dim, generator=g),
        "terminated": torch.rand(n, generator=g) < 0.3,
    }


# ----------------------------------------------------------------------------- config / inputs
@pytest.mark.parametrize(
    "kwargs, word",
    [
        ({"backup": "max"}, "backup"),
        ({"tau": 0.0}, "tau"),
        ({"discount": 1.5}, "discount"),
        ({"num_critics": 0}, "num_critics"),
        ({"hidden_sizes": ()}, "hidden_sizes"),
        ({"actor_lr": -1.0}, "actor_lr"),
        ({"alpha": 0.0, "learn_alpha": True}, "alpha"),
        ({"batch_size": 0}, "batch_size"),
        ({"fused_adam": "yes"}, "fused_adam"),
        ({"linear_kernels": "mkl"}, "linear_kernels"),
    ],
)
def test_config_rejects_bad_values(kwargs, word):
    with pytest.raises(ValueError, match=word):
        SACConfig(**kwargs)


def test_config_from_dict_rejects_unknown_keys():
    assert SACConfig.from_dict({"tau": 0.01, "hidden_sizes": [8, 8]}).hidden_sizes == (8, 8)
    with pytest.raises(ValueError, match="unknown keys"):
        SACConfig.from_dict({"taux": 0.01})


def test_agent_rejects_bad_bounds_and_batches():
    with pytest.raises(ValueError, match="act_low"):
        SACAgent(3, 2, [-1.0], [1.0], SMALL)
    with pytest.raises(ValueError, match="act_low < act_high"):
        SACAgent(3, 1, [1.0], [-1.0], SMALL)
    with pytest.raises(ValueError, match="finite"):
        SACAgent(3, 1, [-np.inf], [1.0], SMALL)
    agent = SACAgent(3, 2, [-1, -1], [1, 1], SMALL)
    batch = random_batch(3, 2)
    with pytest.raises(ValueError, match="act must have shape"):
        agent.update({**batch, "act": batch["act"][:, :1]})
    with pytest.raises(ValueError, match="missing"):
        agent.update({k: v for k, v in batch.items() if k != "rew"})


# ----------------------------------------------------------------------------- actor
def test_actions_stay_in_asymmetric_bounds():
    low, high = np.array([-2.0, 0.0, 10.0]), np.array([2.0, 5.0, 10.5])
    agent = SACAgent(4, 3, low, high, SMALL, seed=1)
    obs = np.random.default_rng(0).normal(scale=1e3, size=(500, 4)).astype(np.float32)  # saturates tanh
    for deterministic in (False, True):
        act = agent.act(obs, deterministic=deterministic)
        assert act.shape == (500, 3) and act.dtype == np.float32
        assert np.all(act >= low.astype(np.float32)) and np.all(act <= high.astype(np.float32))
    # moderate observations use the whole range, centred on the middle of the box
    act = agent.act(np.zeros((2000, 4), np.float32))
    assert np.all(act.min(0) < (low + high) / 2) and np.all(act.max(0) > (low + high) / 2)
    assert agent.act(np.zeros(4, np.float32)).shape == (3,)


def test_squashed_log_prob_matches_change_of_variables():
    g = torch.Generator().manual_seed(0)
    mean = torch.randn(1000, 3, generator=g, dtype=torch.float64)
    log_std = torch.rand(1000, 3, generator=g, dtype=torch.float64) - 1.0
    u = mean + log_std.exp() * torch.randn(1000, 3, generator=g, dtype=torch.float64)
    ours = squashed_log_prob(mean, log_std, u)
    reference = TransformedDistribution(Normal(mean, log_std.exp()), [TanhTransform()])
    expected = reference.log_prob(torch.tanh(u)).sum(-1)
    torch.testing.assert_close(ours, expected, rtol=1e-6, atol=1e-6)


@pytest.mark.parametrize("mean, std", [(0.0, 1.0), (0.7, 0.4), (-1.5, 2.0)])
def test_squashed_density_integrates_to_one(mean, std):
    # integrate pi(a) over a in (-1, 1) numerically: a wrong Jacobian term would not give 1
    a = torch.linspace(-1.0, 1.0, 400_001, dtype=torch.float64)[1:-1]
    u = torch.atanh(a)
    logp = squashed_log_prob(torch.tensor([[mean]], dtype=torch.float64),
                             torch.tensor([[math.log(std)]], dtype=torch.float64), u[:, None])
    # the grid ends at |u| = atanh(1 - 5e-6) = 6.4: the Gaussian mass beyond is not on it
    gauss = Normal(torch.tensor(mean, dtype=torch.float64), torch.tensor(std, dtype=torch.float64))
    on_grid = (gauss.cdf(u[-1]) - gauss.cdf(u[0])).item()
    assert torch.trapezoid(logp.exp(), a).item() == pytest.approx(on_grid, abs=2e-4)
    assert on_grid > 0.99


def test_squashed_log_prob_is_finite_when_saturated():
    u = torch.tensor([[-40.0], [-12.0], [12.0], [40.0]])
    logp = squashed_log_prob(torch.zeros_like(u), torch.zeros_like(u), u)
    assert torch.isfinite(logp).all()
    # log(1 - tanh(u)^2) -> log 4 - 2|u| for large |u|
    expected = -0.5 * u[:, 0] ** 2 - 0.5 * math.log(2 * math.pi) - (math.log(4.0) - 2 * u[:, 0].abs())
    torch.testing.assert_close(logp, expected)


def test_sampled_log_prob_matches_monte_carlo_entropy():
    # a narrow Gaussian far from the tanh's saturation: entropy of a = tanh(u) is about
    # H(u) + E[log(1 - tanh(u)^2)], estimated independently here by numerical integration
    agent = SACAgent(2, 1, [-1.0], [1.0], SMALL, seed=3)
    obs = torch.zeros(200_000, 2)
    with torch.no_grad():
        act, logp = agent.actor.sample(obs, agent.generator)
        mean, log_std = agent.actor.distribution(obs[:1])
    a = torch.linspace(-1, 1, 200_001, dtype=torch.float64)[1:-1]
    p = squashed_log_prob(mean.double(), log_std.double(), torch.atanh(a)[:, None]).exp()
    exact_entropy = -torch.trapezoid(p * torch.log(p.clamp_min(1e-300)), a).item()
    assert (-logp.mean()).item() == pytest.approx(exact_entropy, abs=0.01)
    assert act.abs().max() <= 1.0


# ----------------------------------------------------------------------------- critics
def test_fused_q_ensemble_equals_separate_networks():
    q = QEnsemble(3, 5, (16, 8), torch.Generator().manual_seed(0))
    x = torch.randn(7, 5)
    out = q(x)
    assert out.shape == (3, 7)
    for i in range(3):
        h = x
        for layer, (w, b) in enumerate(zip(q.weights, q.biases, strict=True)):
            h = h @ w[i] + b[i, 0]
            if layer < len(q.weights) - 1:
                h = torch.relu(h)
        torch.testing.assert_close(out[i], h[:, 0])
    # members are initialised independently
    assert not torch.allclose(q.weights[0][0], q.weights[0][1])


def _constant_target_critics(agent: SACAgent, values: list[float]) -> None:
    """Make target critic i output values[i] for every input."""
    with torch.no_grad():
        agent.target_critic.weights[-1].zero_()
        agent.target_critic.biases[-1].copy_(torch.tensor(values).view(-1, 1, 1))


@pytest.mark.parametrize("backup, combined", [("min", -1.0), ("mean", 1.0)])
def test_critic_target_uses_min_or_mean_backup(backup, combined):
    cfg = SACConfig(hidden_sizes=(16, 16), num_critics=3, backup=backup, alpha=0.0, learn_alpha=False, discount=0.9)
    agent = SACAgent(3, 2, [-1, -1], [1, 1], cfg, seed=0)
    _constant_target_critics(agent, [2.0, -1.0, 2.0])  # min -1, mean 1
    batch = random_batch(3, 2)
    y = agent.critic_target(batch)
    done = batch["terminated"].float()
    torch.testing.assert_close(y, batch["rew"] + 0.9 * (1 - done) * combined)
    assert done.sum() > 0  # terminated rows got exactly the reward
    torch.testing.assert_close(y[batch["terminated"]], batch["rew"][batch["terminated"]])


@pytest.mark.parametrize("backup", ["min", "mean"])
def test_critic_target_matches_manual_soft_backup(backup):
    cfg = SACConfig(hidden_sizes=(16, 16), backup=backup, alpha=0.3, learn_alpha=False, discount=0.95)
    agent = SACAgent(3, 2, [-2, 0], [2, 1], cfg, seed=0)
    agent.update(random_batch(3, 2, low=[-2, 0], high=[2, 1], seed=5))  # targets != initial values
    batch = random_batch(3, 2, low=[-2, 0], high=[2, 1], seed=6)
    state = agent.generator.get_state()
    y = agent.critic_target(batch)
    agent.generator.set_state(state)  # replay the same a' ~ pi(.|s')
    with torch.no_grad():
        a_next, logp_next = agent.actor.sample(batch["next_obs"], agent.generator)
        q = agent.target_critic(torch.cat([batch["next_obs"], a_next], -1))
    combined = q.min(0).values if backup == "min" else q.mean(0)
    expected = batch["rew"] + 0.95 * (1 - batch["terminated"].float()) * (combined - 0.3 * logp_next)
    torch.testing.assert_close(y, expected)


def test_soft_target_update_moves_targets_by_tau():
    cfg = SACConfig(hidden_sizes=(16, 16), tau=0.1)
    agent = SACAgent(3, 2, [-1, -1], [1, 1], cfg, seed=0)
    for p in agent.target_critic.parameters():  # make targets differ from the critics first
        p.data.add_(1.0)
    old_targets = [p.detach().clone() for p in agent.target_critic.parameters()]
    agent.update(random_batch(3, 2))
    for old, targ, new in zip(old_targets, agent.target_critic.parameters(), agent.critic.parameters(), strict=True):
        torch.testing.assert_close(targ, 0.9 * old + 0.1 * new)
        assert not torch.allclose(targ, old)


def test_target_and_actor_update_frequencies():
    cfg = SACConfig(hidden_sizes=(16, 16), actor_update_every=2, target_update_every=3)
    agent = SACAgent(3, 2, [-1, -1], [1, 1], cfg, seed=0)
    batch = random_batch(3, 2)
    actor_changed, target_changed = [], []
    for _ in range(6):
        a0 = [p.detach().clone() for p in agent.actor.parameters()]
        t0 = [p.detach().clone() for p in agent.target_critic.parameters()]
        agent.update(batch)
        actor_changed.append(any(not torch.equal(a, p) for a, p in zip(a0, agent.actor.parameters(), strict=True)))
        target_changed.append(any(not torch.equal(t, p) for t, p in zip(t0, agent.target_critic.parameters(), strict=True)))
    assert actor_changed == [True, False, True, False, True, False]
    assert target_changed == [True, False, False, True, False, False]


# ----------------------------------------------------------------------------- temperature
def _bandit_batch(n: int = 256) -> dict:
    g = torch.Generator().manual_seed(0)
    obs = torch.randn(n, 3, generator=g)
    act = torch.rand(n, 2, generator=g) * 2 - 1
    return {"obs": obs, "act": act, "rew": -(act - 0.3).pow(2).sum(-1), "next_obs": obs,
            "terminated": torch.ones(n, dtype=torch.bool)}


def test_learned_temperature_falls_while_entropy_is_above_target():
    cfg = SACConfig(hidden_sizes=(32, 32), alpha=0.5, alpha_lr=1e-2, actor_lr=1e-3, critic_lr=1e-3)
    agent = SACAgent(3, 2, [-1, -1], [1, 1], cfg, seed=0)
    assert agent.target_entropy == -2.0  # default -act_dim
    batch = _bandit_batch()
    hist = [agent.update(batch) for _ in range(300)]
    alphas = [h["alpha"] for h in hist] + [agent.alpha]
    for i, h in enumerate(hist):  # entropy above target on every step -> alpha falls on every step
        assert h["entropy"] > agent.target_entropy
        assert alphas[i + 1] < alphas[i]
    assert agent.alpha < 0.1
    # the entropy has moved toward its target
    assert abs(hist[-1]["entropy"] - agent.target_entropy) < abs(hist[0]["entropy"] - agent.target_entropy) - 1.0


def test_learned_temperature_rises_while_entropy_is_below_target():
    # 2 log 2 = 1.39 nats is the most a distribution on [-1, 1]^2 can have: the target is out of reach
    cfg = SACConfig(hidden_sizes=(32, 32), alpha=0.5, alpha_lr=1e-2, target_entropy=5.0)
    agent = SACAgent(3, 2, [-1, -1], [1, 1], cfg, seed=0)
    batch = _bandit_batch()
    hist = [agent.update(batch) for _ in range(100)]
    alphas = [h["alpha"] for h in hist] + [agent.alpha]
    assert all(b > a for a, b in zip(alphas[:-1], alphas[1:], strict=True))
    assert hist[-1]["entropy"] > hist[0]["entropy"] + 0.3  # pushed toward the target


def test_fixed_temperature_stays_fixed():
    cfg = SACConfig(hidden_sizes=(16, 16), alpha=0.05, learn_alpha=False)
    agent = SACAgent(3, 2, [-1, -1], [1, 1], cfg, seed=0)
    for _ in range(5):
        assert agent.update(random_batch(3, 2))["alpha"] == pytest.approx(0.05)
    assert agent.alpha == pytest.approx(0.05)


# ----------------------------------------------------------------------------- determinism, checkpoints
def _params(agent: SACAgent) -> list[torch.Tensor]:
    return [p.detach().clone() for m in (agent.actor, agent.critic, agent.target_critic) for p in m.parameters()]


def test_same_seed_gives_identical_updates_and_actions():
    runs = []
    for seed in (7, 7, 8):
        torch.manual_seed(seed * 100)  # the global RNG must not matter
        agent = SACAgent(3, 2, [-1, -1], [1, 1], SMALL, seed=seed)
        metrics = [agent.update(random_batch(3, 2, seed=i)) for i in range(5)]
        runs.append((metrics, _params(agent), agent.act(np.ones((4, 3), np.float32))))
    (m0, p0, a0), (m1, p1, a1), (m2, p2, a2) = runs
    assert m0 == m1 and np.array_equal(a0, a1)
    assert all(torch.equal(x, y) for x, y in zip(p0, p1, strict=True))
    assert m0 != m2 and not np.array_equal(a0, a2)


def test_fused_adam_takes_the_same_steps_as_the_default_adam():
    # The fused kernel is a faster path to the same update rule: after ten updates the weights
    # agree with the default implementation's to float32 rounding (not bit for bit).
    plain = SACAgent(3, 2, [-1, -1], [1, 1], SMALL, seed=3)
    fused = SACAgent(3, 2, [-1, -1], [1, 1], dataclasses.replace(SMALL, fused_adam=True), seed=3)
    assert all(group.get("fused") for group in fused.critic_optimizer.param_groups)
    for i in range(10):
        plain.update(random_batch(3, 2, seed=i))
        fused.update(random_batch(3, 2, seed=i))
    moved = False
    for before, x, y in zip(_params(SACAgent(3, 2, [-1, -1], [1, 1], SMALL, seed=3)),
                            _params(plain), _params(fused), strict=True):
        torch.testing.assert_close(y, x, rtol=1e-4, atol=1e-5)
        moved |= not torch.equal(before, x)
    assert moved  # the comparison is of trained weights, not of the initial ones


@pytest.mark.skipif(not torch.backends.mkldnn.is_available(), reason="this torch has no oneDNN")
def test_onednn_linears_compute_the_same_update_as_torch_kernels():
    # The oneDNN path is a faster route to the same function: forward and backward of a layer
    # agree with F.linear, and ten SAC updates give the same weights to float32 rounding.
    from mbrl_lib.agents.onednn_linear import onednn_linear

    g = torch.Generator().manual_seed(0)
    x = torch.randn(33, 7, generator=g, requires_grad=True)
    w = torch.randn(5, 7, generator=g, requires_grad=True)
    b = torch.randn(5, generator=g, requires_grad=True)
    y_ref = torch.nn.functional.linear(x, w, b)
    grads_ref = torch.autograd.grad(y_ref.square().sum(), (x, w, b))
    y = onednn_linear(x, w, b)
    grads = torch.autograd.grad(y.square().sum(), (x, w, b))
    torch.testing.assert_close(y, y_ref)
    for got, want in zip(grads, grads_ref, strict=True):
        torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)

    plain = SACAgent(3, 2, [-1, -1], [1, 1], SMALL, seed=4)
    fast = SACAgent(3, 2, [-1, -1], [1, 1], dataclasses.replace(SMALL, linear_kernels="onednn"), seed=4)
    obs = np.random.default_rng(0).normal(size=(6, 3)).astype(np.float32)
    np.testing.assert_allclose(fast.act(obs, deterministic=True), plain.act(obs, deterministic=True), atol=1e-6)
    for i in range(10):
        m_plain = plain.update(random_batch(3, 2, seed=i))
        m_fast = fast.update(random_batch(3, 2, seed=i))
    assert m_fast["critic_loss"] == pytest.approx(m_plain["critic_loss"], rel=1e-4)
    for x_p, x_f in zip(_params(plain), _params(fast), strict=True):
        torch.testing.assert_close(x_f, x_p, rtol=1e-4, atol=1e-5)
    with pytest.raises(ValueError, match="CPU only"):
        SACAgent(3, 2, [-1, -1], [1, 1], dataclasses.replace(SMALL, linear_kernels="onednn"), device="meta")


def test_state_dict_resumes_training_exactly():
    cfg = SACConfig(hidden_sizes=(16, 16), batch_size=32)
    agent = SACAgent(3, 2, [-1, -1], [1, 1], cfg, seed=0)
    for i in range(3):
        agent.update(random_batch(3, 2, seed=i))
    buffer = io.BytesIO()
    torch.save(agent.state_dict(), buffer)
    continued = [agent.update(random_batch(3, 2, seed=10 + i)) for i in range(3)]

    buffer.seek(0)
    resumed = SACAgent(3, 2, [-1, -1], [1, 1], copy.deepcopy(cfg), seed=123)
    resumed.load_state_dict(torch.load(buffer, weights_only=False))
    assert resumed.num_updates == 3
    replayed = [resumed.update(random_batch(3, 2, seed=10 + i)) for i in range(3)]
    assert replayed == continued  # Adam moments, alpha, RNG state all restored
    assert all(torch.equal(x, y) for x, y in zip(_params(agent), _params(resumed), strict=True))

    # loading a live agent's state (no serialization) must not tie the two agents together
    twin = SACAgent(3, 2, [-1, -1], [1, 1], cfg, seed=5)
    twin.load_state_dict(agent.state_dict())
    batch = random_batch(3, 2, seed=20)
    assert twin.update(batch) == agent.update(batch)

    other = SACAgent(3, 2, [-1, -1], [1, 1], SACConfig(hidden_sizes=(16, 16), tau=0.1), seed=0)
    with pytest.raises(ValueError, match="config"):
        other.load_state_dict(agent.state_dict())


# ----------------------------------------------------------------------------- learning
class PointReach:
    """1-D point: obs (x, goal), action in [-2, 2], x' = clip(x + 0.1 a, -1.5, 1.5), r = -|x' - goal|.

    Episodes last 15 steps and end by time limit only (never ``terminated``)."""

    horizon = 15

    def __init__(self, n: int, seed: int) -> None:
        self.n, self.rng = n, np.random.default_rng(seed)

    def reset(self) -> np.ndarray:
        self.x = self.rng.uniform(-1, 1, self.n)
        self.goal = self.rng.uniform(-1, 1, self.n)
        self.t = 0
        return self._obs()

    def _obs(self) -> np.ndarray:
        return np.stack([self.x, self.goal], 1).astype(np.float32)

    def step(self, act: np.ndarray) -> tuple[np.ndarray, np.ndarray, bool]:
        self.x = np.clip(self.x + 0.1 * act[:, 0], -1.5, 1.5)
        self.t += 1
        return self._obs(), (-np.abs(self.x - self.goal)).astype(np.float32), self.t >= self.horizon

    def mean_return(self, policy, seed: int = 123, n: int = 64) -> float:
        env = PointReach(n, seed)
        obs, total = env.reset(), np.zeros(n)
        for _ in range(self.horizon):
            obs, rew, _ = env.step(policy(obs))
            total += rew
        return float(total.mean())


def test_sac_learns_point_reaching():
    from mbrl_lib.data import ReplayBuffer

    cfg = SACConfig(hidden_sizes=(64, 64), actor_lr=1e-3, critic_lr=1e-3, alpha_lr=1e-3, alpha=0.1,
                    discount=0.9, tau=0.01, batch_size=128)
    agent = SACAgent(2, 1, [-2.0], [2.0], cfg, seed=0)
    env, rng = PointReach(4, seed=0), np.random.default_rng(0)
    random_rng = np.random.default_rng(1)
    random_return = env.mean_return(lambda o: random_rng.uniform(-2, 2, (len(o), 1)))
    buffer = ReplayBuffer(2, 1, 10_000)
    obs = env.reset()
    for step in range(400):  # 1600 env transitions, 375 SAC updates
        act = agent.act(obs) if step >= 25 else rng.uniform(-2, 2, (4, 1)).astype(np.float32)
        next_obs, rew, done = env.step(act)
        buffer.add_batch(obs, act, rew, next_obs, np.zeros(4, bool))  # time limit: not terminated
        obs = env.reset() if done else next_obs
        if step >= 25:
            agent.update({k: torch.from_numpy(v) for k, v in buffer.sample(cfg.batch_size, rng).items()})
    learned_return = env.mean_return(lambda o: agent.act(o, deterministic=True))
    assert random_return < -9.0
    assert learned_return > -3.0, (random_return, learned_return)
