"""Tests of mbrl_lib.planning: imagination, random shooting, CEM and the MPC policy.

The unit tests use small test doubles: an ensemble of exactly known linear systems (the
"perfect model" of a point mass, or deliberately different members) and fake task
functions, so every expected value can be computed independently in numpy.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
import pytest
import torch

from mbrl_lib.planning import (
    CEM,
    ImaginedReturn,
    MPCPolicy,
    RandomShooting,
    imagine_returns,
)

# ----------------------------------------------------------------------------- doubles


class LinearEnsemble:
    """Member e: s' = A_e s + B_e a + c_e (batched torch, one einsum for all members)."""

    def __init__(self, A: np.ndarray, B: np.ndarray, c: np.ndarray | None = None,
                 dtype: torch.dtype = torch.float64) -> None:
        self.A = torch.as_tensor(A, dtype=dtype)  # (E, d, d)
        self.B = torch.as_tensor(B, dtype=dtype)  # (E, d, a)
        E, d, a = self.B.shape
        self.c = torch.zeros(E, d, dtype=dtype) if c is None else torch.as_tensor(c, dtype=dtype)
        self.ensemble_size, self.obs_dim, self.act_dim = E, d, a
        self.device = torch.device("cpu")
        self.calls: list[dict[str, Any]] = []
        self.record = False

    def predict_members(self, obs, act, sample=False, generator=None):
        E = self.ensemble_size
        assert obs.shape[0] == E and act.shape[0] == E
        if self.record:
            self.calls.append({"obs": obs.clone(), "sample": sample})
        lead = obs.shape[1:-1]
        o = obs.reshape(E, -1, self.obs_dim).to(self.A.dtype)
        u = act.reshape(E, -1, self.act_dim).to(self.A.dtype)
        nxt = torch.einsum("eij,enj->eni", self.A, o) + torch.einsum("eij,enj->eni", self.B, u)
        nxt = nxt + self.c[:, None, :]
        return nxt.reshape(E, *lead, self.obs_dim)

    def step_numpy(self, e: int, s: np.ndarray, a: np.ndarray) -> np.ndarray:
        return self.A[e].numpy() @ s + self.B[e].numpy() @ a + self.c[e].numpy()


def point_mass(dims: int = 2, dt: float = 0.1, members: int = 1) -> LinearEnsemble:
    """Perfect model of a point mass: state (position, velocity), x' = x + dt v, v' = v + dt a."""
    d = 2 * dims
    A = np.eye(d)
    A[:dims, dims:] = dt * np.eye(dims)
    B = np.zeros((d, dims))
    B[dims:, :] = dt * np.eye(dims)
    return LinearEnsemble(np.repeat(A[None], members, 0), np.repeat(B[None], members, 0))


@dataclass(frozen=True)
class FakeTask:
    """Stand-in for mbrl_lib.envs.TaskFunctions: batched torch reward/termination."""

    reward_fn: Any
    terminated_fn: Any = None
    obs_dim: int | None = None
    act_dim: int | None = None

    def reward(self, obs, act, next_obs):
        return self.reward_fn(obs, act, next_obs)

    def terminated(self, obs, act, next_obs):
        if self.terminated_fn is None:
            return torch.zeros(next_obs.shape[:-1], dtype=torch.bool, device=next_obs.device)
        return self.terminated_fn(obs, act, next_obs)


def point_mass_task(dims: int = 2, ctrl: float = 0.01) -> FakeTask:
    # r = -||x'||^2 - ctrl ||a||^2: drive the point to the origin
    def reward(obs, act, nxt):
        return -(nxt[..., :dims] ** 2).sum(-1) - ctrl * (act**2).sum(-1)

    return FakeTask(reward, obs_dim=2 * dims, act_dim=dims)


def numpy_return(model: LinearEnsemble, e: int, s0, actions, reward_np, discount=1.0,
                 terminated_np=None) -> float:
    """Step-by-step python rollout of member e (the true system) with numpy rewards."""
    s, total, alive = np.asarray(s0, dtype=np.float64), 0.0, True
    for t, a in enumerate(np.asarray(actions, dtype=np.float64)):
        nxt = model.step_numpy(e, s, a)
        if alive:
            total += discount**t * reward_np(s, a, nxt)
            if terminated_np is not None and terminated_np(s, a, nxt):
                alive = False
        s = nxt
    return total


# One-step problems: identity model, horizon 1, reward -||a - a*(s)||^2 with a* = 0.5 s.
def identity_model(dim: int, members: int = 1) -> LinearEnsemble:
    return LinearEnsemble(np.repeat(np.eye(dim)[None], members, 0), np.zeros((members, dim, dim)))


def quadratic_task(dim: int) -> FakeTask:
    def reward(obs, act, nxt):
        return -((act - 0.5 * obs) ** 2).sum(-1)

    return FakeTask(reward, obs_dim=dim, act_dim=dim)


# ----------------------------------------------------------------------------- imagination


@pytest.mark.parametrize("discount", [1.0, 0.9])
def test_perfect_model_reproduces_true_returns(discount):
    model, task = point_mass(2), point_mass_task(2)
    rng = np.random.default_rng(0)
    P, K, H = 3, 5, 12
    s0 = rng.normal(size=(P, 4))
    acts = rng.uniform(-1, 1, size=(P, K, H, 2))
    got = imagine_returns(model, task, torch.as_tensor(s0), torch.as_tensor(acts), discount=discount)
    assert got.shape == (P, K) and got.dtype == torch.float64

    def r_np(s, a, n):
        return -np.sum(n[:2] ** 2) - 0.01 * np.sum(a**2)

    want = np.array([[numpy_return(model, 0, s0[p], acts[p, k], r_np, discount) for k in range(K)]
                     for p in range(P)])
    np.testing.assert_allclose(got.numpy(), want, rtol=1e-12, atol=1e-12)


def test_ensemble_return_is_mean_of_member_returns():
    rng = np.random.default_rng(1)
    d, a = 3, 2
    A = np.stack([np.eye(d), 0.9 * np.eye(d) + 0.05 * rng.normal(size=(d, d))])
    B = rng.normal(size=(2, d, a))
    model = LinearEnsemble(A, B, c=np.array([[0.0] * d, [0.1] * d]))
    task = FakeTask(lambda o, u, n: n.sum(-1) - (u**2).sum(-1))
    P, K, H = 2, 4, 6
    s0 = rng.normal(size=(P, d))
    acts = rng.uniform(-1, 1, size=(P, K, H, a))
    got = imagine_returns(model, task, torch.as_tensor(s0), torch.as_tensor(acts)).numpy()

    def r_np(s, u, n):
        return n.sum() - (u**2).sum()

    per_member = np.array([[[numpy_return(model, e, s0[p], acts[p, k], r_np) for k in range(K)]
                            for p in range(P)] for e in range(2)])
    assert np.abs(per_member[0] - per_member[1]).min() > 1e-3  # the members really differ
    np.testing.assert_allclose(got, per_member.mean(0), rtol=1e-12, atol=1e-12)


def test_termination_stops_reward_accumulation():
    # 1-D: x' = x + a, reward x', terminated once x' >= 3. The terminating step's reward
    # counts (as env.step returns it), later ones do not.
    model = LinearEnsemble(np.ones((1, 1, 1)), np.ones((1, 1, 1)))
    task = FakeTask(lambda o, u, n: n[..., 0], lambda o, u, n: n[..., 0] >= 3)
    acts = torch.tensor([[[1.0] * 5, [0.5] * 5, [3.0, -10.0, 0.0, 0.0, 0.0]]]).unsqueeze(-1)  # (1,3,5,1)
    got = imagine_returns(model, task, torch.zeros(1, 1, dtype=torch.float64), acts.double())
    # seq 0: 1 + 2 + 3 (terminates at x'=3); seq 1: 0.5+1+1.5+2+2.5; seq 2: 3 then stop
    np.testing.assert_allclose(got.numpy(), [[6.0, 7.5, 3.0]])
    got_disc = imagine_returns(model, task, torch.zeros(1, 1, dtype=torch.float64), acts.double(),
                               discount=0.5)
    np.testing.assert_allclose(got_disc[0, 0].item(), 1 + 0.5 * 2 + 0.25 * 3)


def test_divergence_after_termination_does_not_poison_the_return():
    # x' = 1e200 x + a blows up to inf/NaN after the terminating step; its reward must not count.
    model = LinearEnsemble(np.full((1, 1, 1), 1e200), np.ones((1, 1, 1)))
    task = FakeTask(lambda o, u, n: n[..., 0] * 0 + 1.0, lambda o, u, n: n[..., 0].abs() >= 1)
    acts = torch.tensor([[[[1.0], [0.0], [0.0], [0.0]]]], dtype=torch.float64)
    got = imagine_returns(model, task, torch.zeros(1, 1, dtype=torch.float64), acts)
    assert got.item() == 1.0


def test_nan_returns_never_win():
    objective_calls = []

    def objective(obs, acts):  # candidate 0 scores NaN, the others -(a - 0.3)^2
        r = -((acts[..., 0, 0] - 0.3) ** 2)
        r[:, 0] = float("nan")
        objective_calls.append(r)
        return r

    rs = RandomShooting(50, 1, [-1], [1], seed=0, objective=objective)
    rs.plan(torch.zeros(2, 1))
    best = objective_calls[0][:, 1:].max(1).values
    assert torch.equal(rs.last_returns.max(1).values, best)
    cem = CEM(50, 1, [-1], [1], num_iters=2, num_elites=5, alpha=1.0, seed=0, objective=objective)
    cem.plan(torch.zeros(2, 1))
    assert torch.isfinite(cem.last_elite_returns).all()


def test_termination_is_per_member():
    # Member 0 reaches the terminal set, member 1 never does: return = mean of both.
    model = LinearEnsemble(np.ones((2, 1, 1)), np.array([[[1.0]], [[0.1]]]))
    task = FakeTask(lambda o, u, n: torch.ones_like(n[..., 0]), lambda o, u, n: n[..., 0] >= 2)
    acts = torch.ones(1, 1, 4, 1, dtype=torch.float64)
    got = imagine_returns(model, task, torch.zeros(1, 1, dtype=torch.float64), acts)
    np.testing.assert_allclose(got.item(), (2 + 4) / 2)


class OneHotEnsemble(LinearEnsemble):
    """Member e adds the unit vector e_e to the state: a particle's state counts its members."""

    def __init__(self, members: int = 3) -> None:
        super().__init__(np.repeat(np.eye(members)[None], members, 0), np.zeros((members, members, 1)),
                         c=np.eye(members))
        self.record = True


def test_ts1_redraws_members_tsinf_keeps_them():
    E, H, P, K, G = 3, 6, 2, 50, 4
    start = torch.zeros(P, E, dtype=torch.float64)
    acts = torch.zeros(P, K, H, 1, dtype=torch.float64)
    task = FakeTask(lambda o, u, n: n.max(-1).values)

    m_inf = OneHotEnsemble(E)
    r_inf = imagine_returns(m_inf, task, start, acts, propagation="tsinf", num_particles=E * G)
    # tsinf: member e only ever sees particles that were always on member e
    for t, call in enumerate(m_inf.calls):
        assert call["sample"] is True
        for e in range(E):
            expect = torch.zeros(E, dtype=torch.float64)
            expect[e] = t
            assert torch.equal(call["obs"][e], expect.expand_as(call["obs"][e]))
    np.testing.assert_allclose(r_inf.numpy(), np.full((P, K), H * (H + 1) / 2))

    m_ts1 = OneHotEnsemble(E)
    gen = torch.Generator().manual_seed(0)
    r_ts1 = imagine_returns(m_ts1, task, start, acts, propagation="ts1", num_particles=E * G,
                            generator=gen)
    # every state is a count vector of the members visited so far: entries sum to t
    for t, call in enumerate(m_ts1.calls):
        assert call["obs"].shape == (E, P * K * G, E)
        np.testing.assert_allclose(call["obs"].sum(-1).numpy(), t)
    # at step 1 member e gets particles previously on any member, uniformly: P(same) = 1/3
    prev = m_ts1.calls[1]["obs"].argmax(-1)  # (E, N) member of step 0
    same = (prev == torch.arange(E)[:, None]).double().mean().item()
    assert abs(same - 1 / E) < 0.05
    # each candidate's particles are split evenly over the members at every step
    counts = torch.stack([(prev == e).reshape(E, P * K, G).sum((0, 2)) for e in range(E)])
    assert torch.all(counts == G)
    # switching members lowers max(count): ts1 returns are below the tsinf ones
    assert (r_ts1 < r_inf).all()


def test_expectation_uses_means_and_rejects_useless_particles():
    model = OneHotEnsemble(3)
    task = FakeTask(lambda o, u, n: n.max(-1).values)
    start, acts = torch.zeros(1, 3, dtype=torch.float64), torch.zeros(1, 2, 3, 1, dtype=torch.float64)
    imagine_returns(model, task, start, acts)
    assert all(call["sample"] is False for call in model.calls)
    assert model.calls[0]["obs"].shape == (3, 2, 3)  # (E, P*K, obs_dim)
    with pytest.raises(ValueError, match="num_particles"):
        imagine_returns(model, task, start, acts, num_particles=2)
    out = imagine_returns(model, task, start, acts, num_particles=2, sample=True)
    assert out.shape == (1, 2)


def test_chunked_imagination_equals_one_call():
    rng = np.random.default_rng(3)
    A = np.stack([np.eye(3), 0.8 * np.eye(3)])
    model = LinearEnsemble(A, rng.normal(size=(2, 3, 2)))
    model.record = True
    task = FakeTask(lambda o, u, n: -(n**2).sum(-1), lambda o, u, n: n[..., 0] > 1.5)
    s0 = torch.as_tensor(rng.normal(size=(3, 3)))
    acts = torch.as_tensor(rng.uniform(-1, 1, size=(3, 7, 4, 2)))
    for prop, n_part in (("expectation", 1), ("tsinf", 4)):
        whole = imagine_returns(model, task, s0, acts, propagation=prop, num_particles=n_part,
                                chunk_size=None)
        model.calls.clear()
        parts = imagine_returns(model, task, s0, acts, propagation=prop, num_particles=n_part,
                                chunk_size=5 * n_part // (1 if prop == "expectation" else 2))
        torch.testing.assert_close(parts, whole, rtol=1e-12, atol=1e-12)
        assert max(c["obs"].shape[1] for c in model.calls) <= 5 * n_part
        assert len(model.calls) == 4 * math.ceil(21 / 5)  # H steps per block of 5 candidates
    with pytest.raises(ValueError, match="chunk_size"):
        imagine_returns(model, task, s0, acts, chunk_size=0)


def test_auto_blocks_follow_the_models_preference_with_the_same_returns(monkeypatch):
    from mbrl_lib.envs import get_task
    from mbrl_lib.hardware import keeps_freed_memory
    from mbrl_lib.models import DynamicsModel
    from mbrl_lib.models.inference import ONEDNN_ROWS_PER_CALL
    from mbrl_lib.planning.imagination import CPU_CHUNK_SIZE

    task = get_task("mbrl_lib/HalfCheetah-v0")
    model = DynamicsModel(21, 6, ensemble_size=3, hidden_sizes=(32, 32), seed=0)
    g = torch.Generator().manual_seed(0)
    s0, acts = torch.randn(3, 21, generator=g), torch.rand(3, 1000, 2, 6, generator=g) * 2 - 1
    rows = []
    real = model.predict_members
    monkeypatch.setattr(model, "predict_members", lambda o, a, **kw: rows.append(o.shape[1]) or real(o, a, **kw))
    returns = {}
    for backend in ("bmm", "onednn"):
        if backend == "onednn" and not torch.backends.mkldnn.is_available():
            continue
        model.inference_backend = backend
        rows.clear()
        returns[backend] = imagine_returns(model, task, s0, acts)            # chunk_size="auto"
        preferred = model.preferred_cpu_rows_per_call
        if backend == "bmm":
            assert preferred is None and max(rows) == CPU_CHUNK_SIZE         # blocks of 2,048 rows
        elif keeps_freed_memory():                                          # oneDNN on glibc
            assert preferred == ONEDNN_ROWS_PER_CALL and rows == [3000, 3000]   # the batch whole
        torch.testing.assert_close(imagine_returns(model, task, s0, acts, chunk_size=None), returns[backend],
                                   rtol=1e-6, atol=1e-4)
    model.set_inference_dtype(torch.bfloat16)
    assert model.preferred_cpu_rows_per_call is None                        # oneDNN is float32 only


def test_imagination_argument_errors():
    model, task = point_mass(1, members=3), point_mass_task(1)
    s0, acts = torch.zeros(2, 2, dtype=torch.float64), torch.zeros(2, 4, 3, 1, dtype=torch.float64)
    with pytest.raises(ValueError, match="start_obs"):
        imagine_returns(model, task, torch.zeros(2, 3), acts)
    with pytest.raises(ValueError, match="start_obs"):
        imagine_returns(model, task, torch.zeros(2), acts)
    with pytest.raises(ValueError, match="actions"):
        imagine_returns(model, task, s0, torch.zeros(2, 4, 1))
    with pytest.raises(ValueError, match="episodes"):
        imagine_returns(model, task, s0, torch.zeros(3, 4, 3, 1))
    with pytest.raises(ValueError, match="propagation"):
        imagine_returns(model, task, s0, acts, propagation="ts2")  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="multiple of the ensemble size 3"):
        imagine_returns(model, task, s0, acts, propagation="ts1", num_particles=4)
    with pytest.raises(ValueError, match="discount"):
        imagine_returns(model, task, s0, acts, discount=1.5)
    with pytest.raises(TypeError, match="start_obs"):
        imagine_returns(model, task, np.zeros((2, 2)), acts)  # type: ignore[arg-type]


def test_imagination_dtypes_follow_model_and_accumulate_in_fp32():
    class HalfModel(LinearEnsemble):
        def predict_members(self, obs, act, sample=False, generator=None):
            return super().predict_members(obs, act).to(torch.bfloat16)

    model = HalfModel(np.repeat(np.eye(2)[None], 2, 0), np.repeat(np.eye(2)[None], 2, 0),
                      dtype=torch.float32)
    task = FakeTask(lambda o, u, n: (n * n).sum(-1))
    out = imagine_returns(model, task, torch.ones(1, 2), torch.full((1, 3, 4, 2), 0.1))
    assert out.dtype == torch.float32
    assert torch.isfinite(out).all()


# ----------------------------------------------------------------------------- planners


def _quadratic_setup(P: int, dim: int = 2, seed: int = 0):
    obs = torch.as_tensor(np.random.default_rng(seed).uniform(-1.6, 1.6, size=(P, dim)))
    objective = ImaginedReturn(identity_model(dim), quadratic_task(dim))
    return obs, objective, 0.5 * obs  # optimum a* = 0.5 s, inside [-1, 1]


def test_cem_and_random_shooting_find_quadratic_optimum():
    P, K = 16, 200
    obs, objective, best = _quadratic_setup(P)
    cem = CEM(K, 1, num_iters=5, num_elites=20, alpha=1.0, act_low=[-1, -1], act_high=[1, 1],
              seed=0, objective=objective)
    rs = RandomShooting(K, 1, [-1, -1], [1, 1], seed=0, objective=objective)
    a_cem, a_rs = cem.plan(obs), rs.plan(obs)
    assert a_cem.shape == a_rs.shape == (P, 2)
    err_cem = (a_cem - best).norm(dim=1)
    err_rs = (a_rs - best).norm(dim=1)
    assert err_cem.max() < 0.02, err_cem
    assert err_rs.max() < 0.25, err_rs
    assert err_cem.mean() < 0.3 * err_rs.mean()  # CEM beats random shooting at equal K
    # the returned random-shooting action is the best sampled one
    returns = rs.last_returns
    assert returns is not None and torch.equal(rs.last_plan[:, 0], a_rs)
    assert torch.allclose(objective(obs, rs.last_plan.unsqueeze(1)).squeeze(1), returns.max(1).values)


def test_planner_longer_horizon_1d():
    # Two-step problem with a separable reward: both steps' optima must be found.
    model = identity_model(1)
    task = FakeTask(lambda o, u, n: -((u - 0.5 * o) ** 2).sum(-1))
    obs = torch.tensor([[0.8], [-1.2]], dtype=torch.float64)
    cem = CEM(300, 2, [-1], [1], num_iters=6, num_elites=30, alpha=0.9, seed=3, objective=ImaginedReturn(model, task))
    cem.plan(obs)
    np.testing.assert_allclose(cem.last_mean.squeeze(-1).numpy(),
                               0.5 * obs.numpy().repeat(2, 1), atol=0.03)


class RecordingObjective:
    """Wraps an objective and keeps every (actions, returns) it was asked for."""

    def __init__(self, inner):
        self.inner, self.seen = inner, []

    def __call__(self, obs, actions):
        ret = self.inner(obs, actions)
        self.seen.append((actions.clone(), ret.clone()))
        return ret


def test_cem_elites_and_smoothing():
    P, K, J = 3, 40, 7
    obs, inner, _ = _quadratic_setup(P, seed=4)
    low, high = [-1.0, -0.5], [1.0, 0.5]
    mid = torch.tensor([0.0, 0.0], dtype=torch.float64)
    std0 = (torch.tensor(high) - torch.tensor(low)).double() / math.sqrt(12)

    rec = RecordingObjective(inner)
    cem = CEM(K, 3, num_iters=1, num_elites=J, alpha=1.0, act_low=low, act_high=high, seed=1, objective=rec)
    action = cem.plan(obs)
    (seqs, ret), = rec.seen
    # iteration 0 is uniform within the bounds
    assert (seqs >= torch.tensor(low, dtype=torch.float64)).all()
    assert (seqs <= torch.tensor(high, dtype=torch.float64)).all()
    top = ret.topk(J, dim=1).indices
    elites = torch.stack([seqs[p, top[p]] for p in range(P)])  # (P, J, H, A)
    # alpha = 1: the mean and std ARE the elites' mean and (population) std
    torch.testing.assert_close(cem.last_mean, elites.mean(1), rtol=0, atol=1e-12)
    torch.testing.assert_close(cem.last_std, elites.std(1, correction=0), rtol=0, atol=1e-12)
    torch.testing.assert_close(cem.last_elite_returns, ret.topk(J, dim=1).values)
    torch.testing.assert_close(action, elites.mean(1)[:, 0])
    # the elites are the top J: every elite beats every non-elite
    for p in range(P):
        mask = torch.zeros(K, dtype=torch.bool)
        mask[top[p]] = True
        assert ret[p, mask].min() >= ret[p, ~mask].max()

    # alpha = 0: the distribution never moves, whatever the elites
    cem0 = CEM(K, 3, num_iters=4, num_elites=J, alpha=0.0, act_low=low, act_high=high, seed=1, objective=inner)
    a0 = cem0.plan(obs)
    torch.testing.assert_close(cem0.last_mean, mid.expand(P, 3, 2), rtol=0, atol=0)
    torch.testing.assert_close(cem0.last_std, std0.expand(P, 3, 2), rtol=0, atol=1e-15)
    torch.testing.assert_close(a0, mid.expand(P, 2), rtol=0, atol=0)

    # 0 < alpha < 1: mean <- alpha * elite_mean + (1 - alpha) * mean, same for std
    rec2 = RecordingObjective(inner)
    cem2 = CEM(K, 3, num_iters=2, num_elites=J, alpha=0.3, act_low=low, act_high=high, seed=2, objective=rec2)
    cem2.plan(obs)
    mean, std = mid.expand(P, 3, 2), std0.expand(P, 3, 2)
    for seqs, ret in rec2.seen:
        top = ret.topk(J, dim=1).indices
        el = torch.stack([seqs[p, top[p]] for p in range(P)])
        mean = 0.3 * el.mean(1) + 0.7 * mean
        std = 0.3 * el.std(1, correction=0) + 0.7 * std
    torch.testing.assert_close(cem2.last_mean, mean, rtol=0, atol=1e-12)
    torch.testing.assert_close(cem2.last_std, std, rtol=0, atol=1e-12)
    # iteration 1 samples around the refit distribution, clipped to the bounds
    s1 = rec2.seen[1][0]
    assert (s1.abs() <= torch.tensor(high, dtype=torch.float64)).all()


def test_random_shooting_warm_start_shifts_plan():
    P, K, H = 2, 30, 5
    obs, inner, _ = _quadratic_setup(P, seed=5)
    rec = RecordingObjective(inner)
    rs = RandomShooting(K, H, [-1, -1], [1, 1], warm_start=True, seed=0, objective=rec)
    rs.plan(obs)
    first = rs.last_plan.clone()
    rs.plan(obs)
    cand0 = rec.seen[1][0][:, 0]  # (P, H, A)
    torch.testing.assert_close(cand0[:, :-1], first[:, 1:], rtol=0, atol=0)
    # only candidate 0 is warm: the rest are fresh uniform samples
    assert not torch.equal(rec.seen[1][0][:, 1:, :-1], rec.seen[0][0][:, 1:, 1:])
    # reset(mask) forgets episode 0 only
    keep = rs.last_plan.clone()
    rs.reset(np.array([True, False]))
    rs.plan(obs)
    cand0 = rec.seen[2][0][:, 0]
    assert not torch.equal(cand0[0, :-1], keep[0, 1:])
    torch.testing.assert_close(cand0[1, :-1], keep[1, 1:], rtol=0, atol=0)
    # without warm start nothing is carried over
    rec_cold = RecordingObjective(inner)
    cold = RandomShooting(K, H, [-1, -1], [1, 1], seed=0, objective=rec_cold)
    cold.plan(obs)
    cold.plan(obs)
    assert not torch.equal(rec_cold.seen[1][0][:, 0, :-1], cold.last_plan[:, 1:])


def test_cem_warm_start_shifts_mean_and_resets_std():
    P, K, H = 2, 200, 4
    obs, _, _ = _quadratic_setup(P, seed=6)
    # an objective that wants a different action at every step, so the plan is not constant
    targets = torch.linspace(-0.6, 0.6, H, dtype=torch.float64)

    def objective(o, acts):  # (P, K, H, A): reward -||a_t - target_t||^2 per step
        return -((acts - targets.view(1, 1, H, 1)) ** 2).sum((-1, -2))

    rec = RecordingObjective(objective)
    cem = CEM(K, H, [-1, -1], [1, 1], num_iters=5, num_elites=20, alpha=1.0, warm_start=True, seed=0, objective=rec)
    cem.plan(obs)
    first_mean = cem.last_mean.clone()
    np.testing.assert_allclose(first_mean[..., 0].numpy(), targets.expand(P, H).numpy(), atol=0.1)
    cem.alpha = 0.0  # freeze the refit to see the initial distribution of the next call
    cem.plan(obs)
    shifted = torch.cat([first_mean[:, 1:], torch.zeros(P, 1, 2, dtype=torch.float64)], 1)
    torch.testing.assert_close(cem.last_mean, shifted, rtol=0, atol=0)  # pad: mid-action 0
    std0 = torch.full((P, H, 2), 2 / math.sqrt(12), dtype=torch.float64)
    torch.testing.assert_close(cem.last_std, std0)  # std reset to the initial one
    # the warm first iteration samples around the shifted mean, not uniformly
    s = rec.seen[5][0]  # (P, K, H, A) first samples of the second call
    np.testing.assert_allclose(s.mean(1).numpy(), shifted.numpy(), atol=0.12)


def test_planners_are_deterministic_given_seed():
    obs, objective, _ = _quadratic_setup(4, seed=7)

    def make(seed, cls):
        if cls is CEM:
            return CEM(64, 3, [-1, -1], [1, 1], num_iters=3, num_elites=8, alpha=0.8, seed=seed, warm_start=True,
                       objective=objective)
        return RandomShooting(64, 3, [-1, -1], [1, 1], seed=seed, warm_start=True, objective=objective)

    for cls in (CEM, RandomShooting):
        a, b, c = make(11, cls), make(11, cls), make(12, cls)
        for _ in range(3):
            xa, xb, xc = a.plan(obs), b.plan(obs), c.plan(obs)
            assert torch.equal(xa, xb)
        assert not torch.equal(xa, xc)
    g1, g2 = torch.Generator().manual_seed(5), torch.Generator().manual_seed(5)
    r1 = RandomShooting(64, 3, [-1, -1], [1, 1], generator=g1, objective=objective).plan(obs)
    r2 = RandomShooting(64, 3, [-1, -1], [1, 1], generator=g2, objective=objective).plan(obs)
    assert torch.equal(r1, r2)


def test_planner_argument_errors():
    lo, hi = [-1.0], [1.0]
    with pytest.raises(ValueError, match="num_elites"):
        CEM(10, 5, lo, hi, num_iters=2, num_elites=11, alpha=0.5)
    with pytest.raises(ValueError, match="num_elites"):
        CEM(10, 5, lo, hi, num_iters=2, num_elites=0, alpha=0.5)
    with pytest.raises(ValueError, match="horizon"):
        CEM(10, 0, lo, hi, num_iters=2, num_elites=5, alpha=0.5)
    with pytest.raises(ValueError, match="horizon"):
        RandomShooting(10, 0, lo, hi)
    with pytest.raises(ValueError, match="alpha"):
        CEM(10, 5, lo, hi, num_iters=2, num_elites=5, alpha=1.5)
    with pytest.raises(ValueError, match="alpha"):
        CEM(10, 5, lo, hi, num_iters=2, num_elites=5, alpha=-0.1)
    with pytest.raises(ValueError, match="num_iters"):
        CEM(10, 5, lo, hi, num_iters=0, num_elites=5, alpha=0.5)
    with pytest.raises(ValueError, match="num_sequences"):
        RandomShooting(0, 5, lo, hi)
    with pytest.raises(TypeError, match="num_sequences"):
        RandomShooting(10.5, 5, lo, hi)  # type: ignore[arg-type]
    with pytest.raises(ValueError, match="act_low"):
        RandomShooting(10, 5, [1.0], [-1.0])
    with pytest.raises(ValueError, match="same length"):
        RandomShooting(10, 5, [-1.0, -1.0], [1.0])
    with pytest.raises(ValueError, match="init_std"):
        CEM(10, 5, lo, hi, num_iters=2, num_elites=5, alpha=0.5, init_std=[0.1, 0.2])
    rs = RandomShooting(10, 5, lo, hi, seed=0)
    with pytest.raises(ValueError, match="objective"):
        rs.plan(torch.zeros(2, 1))
    objective = ImaginedReturn(identity_model(1), quadratic_task(1))
    with pytest.raises(ValueError, match="start_obs"):
        rs.plan(torch.zeros(3), objective)
    with pytest.raises(ValueError, match="start_obs"):
        rs.plan(torch.zeros(2, 3, dtype=torch.float64), objective)  # obs_dim 3 vs model's 1
    with pytest.raises(TypeError, match="floating"):
        rs.plan(torch.zeros(2, 1, dtype=torch.long), objective)
    with pytest.raises(ValueError, match=r"\(P, K\)"):
        rs.plan(torch.zeros(2, 1), lambda o, a: torch.zeros(2))
    rs_warm = RandomShooting(10, 5, lo, hi, seed=0, warm_start=True, objective=objective)
    rs_warm.plan(torch.zeros(2, 1, dtype=torch.float64))
    with pytest.raises(ValueError, match="mask"):
        rs_warm.reset(np.array([True, False, True]))


# ----------------------------------------------------------------------------- MPC policy


def test_mpc_point_mass_reaches_target_closed_loop():
    model, task = point_mass(2, members=2), point_mass_task(2)
    planner = CEM(150, 12, [-1, -1], [1, 1], num_iters=3, num_elites=15, alpha=0.9, seed=0, warm_start=True)
    policy = MPCPolicy(model, task, planner, dtype=torch.float64)
    obs = np.array([[1.0, -0.6, 0.0, 0.0], [-0.5, 0.8, 0.3, 0.0]])
    start_dist = np.linalg.norm(obs[:, :2], axis=1)
    for _ in range(50):
        act = policy(obs)
        assert act.shape == (2, 2) and act.dtype == np.float32
        assert np.all(np.abs(act) <= 1.0)
        obs = np.stack([model.step_numpy(0, obs[i], act[i].astype(np.float64)) for i in range(2)])
    dist = np.linalg.norm(obs[:, :2], axis=1)
    assert np.all(dist < 0.1), (start_dist, dist)
    assert np.all(np.linalg.norm(obs[:, 2:], axis=1) < 0.3)  # and nearly stopped


def test_mpc_policy_interface():
    model, task = point_mass(1, members=3), point_mass_task(1)

    class WithDtype(LinearEnsemble):
        inference_dtype = torch.float32
        log: list = []

        def set_inference_dtype(self, dt):
            self.log.append(dt)
            self.inference_dtype = dt

    m = WithDtype(model.A.numpy(), model.B.numpy(), dtype=torch.float32)
    planner = RandomShooting(32, 4, [-1], [1], seed=0, warm_start=True)
    policy = MPCPolicy(m, task, planner, propagation="ts1", num_particles=3, seed=0,
                       inference_dtype=torch.bfloat16)
    a1 = policy(np.zeros((3, 2), dtype=np.float32))
    assert a1.shape == (3, 1) and a1.dtype == np.float32
    assert m.log == [torch.bfloat16, torch.float32]  # set for the call, then restored
    assert m.inference_dtype == torch.float32
    a_single = policy(np.zeros(2))
    assert a_single.shape == (1,)
    policy.reset(np.array([True]))
    policy.reset()
    with pytest.raises(ValueError, match="obs"):
        policy(np.zeros((3, 5)))
    with pytest.raises(ValueError, match="act_dim"):
        MPCPolicy(m, task, RandomShooting(8, 2, [-1, -1], [1, 1]))
    with pytest.raises(TypeError, match="planner"):
        MPCPolicy(m, task, object())  # type: ignore[arg-type]
    with pytest.raises(TypeError, match="set_inference_dtype"):
        MPCPolicy(model, task, planner, inference_dtype=torch.bfloat16)
    # same seeds -> same actions, also with ts1 permutations
    acts = []
    for _ in range(2):
        p = MPCPolicy(m, task, RandomShooting(32, 4, [-1], [1], seed=3), propagation="ts1",
                      num_particles=6, seed=9)
        acts.append(p(np.ones((2, 2))))
    np.testing.assert_array_equal(acts[0], acts[1])


@pytest.mark.gpu
def test_imagination_on_cuda_matches_cpu():
    model, task = point_mass(2, members=3), point_mass_task(2)
    s0, acts = torch.randn(2, 4, dtype=torch.float64), torch.rand(2, 8, 5, 2, dtype=torch.float64)
    cpu = imagine_returns(model, task, s0, acts)
    model.A, model.B, model.c = model.A.cuda(), model.B.cuda(), model.c.cuda()
    gpu = imagine_returns(model, task, s0.cuda(), acts.cuda())
    torch.testing.assert_close(gpu.cpu(), cpu)


# ----------------------------------------------------------------------------- integration
# With the real DynamicsModel (mbrl_lib.models) and the real task functions (mbrl_lib.envs).


def _real_model(gaussian: bool = False, seed: int = 0):
    from mbrl_lib.models import DynamicsModel

    model = DynamicsModel(4, 2, ensemble_size=3, hidden_sizes=(32, 32), gaussian=gaussian, seed=seed)
    rng = np.random.default_rng(seed)
    obs = rng.uniform(-1, 1, size=(500, 4)).astype(np.float32)
    act = rng.uniform(-1, 1, size=(500, 2)).astype(np.float32)
    model.update_normalizer(obs, act, obs + 0.1 * act.repeat(2, 1))
    return model


def test_real_model_imagination_matches_member_by_member_rollout():
    from mbrl_lib.envs import get_task

    task = get_task("mbrl_lib/Obstacles-v0")
    model = _real_model()
    gen = torch.Generator().manual_seed(0)
    P, K, H = 2, 6, 5
    start = torch.rand(P, 4, generator=gen) * 2 - 1
    acts = torch.rand(P, K, H, 2, generator=gen) * 2 - 1
    got = imagine_returns(model, task, start, acts)
    # reference: each member alone, one candidate at a time, with model.predict
    want = torch.zeros(P, K)
    for p in range(P):
        for k in range(K):
            per_member = []
            for e in range(3):
                s, total, alive = start[p], 0.0, True
                for t in range(H):
                    nxt = model.predict(s, acts[p, k, t])[e]
                    if alive:
                        total += float(task.reward(s, acts[p, k, t], nxt))
                        alive = not bool(task.terminated(s, acts[p, k, t], nxt))
                    s = nxt
                per_member.append(total)
            want[p, k] = float(np.mean(per_member))
    torch.testing.assert_close(got, want, rtol=1e-5, atol=1e-5)


def test_real_gaussian_model_trajectory_sampling_and_bf16():
    from mbrl_lib.envs import get_task

    task = get_task("mbrl_lib/Obstacles-v0")
    model = _real_model(gaussian=True)
    start = torch.zeros(2, 4)
    acts = torch.rand(2, 8, 4, 2, generator=torch.Generator().manual_seed(1)) * 2 - 1
    outs = {}
    for prop in ("expectation", "ts1", "tsinf"):
        runs = [imagine_returns(model, task, start, acts, propagation=prop, num_particles=6 if prop != "expectation" else 1,
                                generator=torch.Generator().manual_seed(3)) for _ in range(2)]
        assert runs[0].shape == (2, 8) and torch.isfinite(runs[0]).all()
        torch.testing.assert_close(runs[0], runs[1], rtol=0, atol=0)  # seeded -> identical
        outs[prop] = runs[0]
    assert not torch.equal(outs["ts1"], outs["tsinf"])  # sampling really happens
    # bf16 planning on the real model: close to fp32, returns in fp32, dtype restored
    planner = RandomShooting(64, 4, task.act_low, task.act_high, seed=0)
    policy = MPCPolicy(model, task, planner, inference_dtype=torch.bfloat16, seed=0)
    act = policy(np.zeros((3, 4), dtype=np.float32))
    assert act.shape == (3, 2) and np.all(np.abs(act) <= 1)
    assert model.inference_dtype == torch.float32
    model.set_inference_dtype(torch.bfloat16)
    r16 = imagine_returns(model, task, start, acts)
    model.set_inference_dtype(torch.float32)
    r32 = imagine_returns(model, task, start, acts)
    assert r16.dtype == torch.float32
    torch.testing.assert_close(r16, r32, rtol=0.05, atol=0.05)


def test_obstacles_mpc_with_briefly_trained_model():
    """Problem 2 in miniature: random data, a briefly trained ensemble, MPC beats -70."""
    from mbrl_lib.data import RandomPolicy, collect_episodes, make_vector_env
    from mbrl_lib.envs import get_task
    from mbrl_lib.models import DynamicsModel

    env_id = "mbrl_lib/Obstacles-v0"
    task = get_task(env_id)
    env = make_vector_env(env_id, 4)
    try:
        data = collect_episodes(env, RandomPolicy(env.single_action_space, seed=0), num_episodes=20, seed=0)
        random_return = float(np.mean(data.episode_returns))
        model = DynamicsModel(4, 2, ensemble_size=3, hidden_sizes=(64, 64), seed=0)
        model.update_normalizer(data.transitions["obs"], data.transitions["act"], data.transitions["next_obs"])
        model.train_steps(data.transitions, num_steps=600, batch_size=256, generator=0)
        planner = RandomShooting(300, 10, task.act_low, task.act_high, seed=0)
        policy = MPCPolicy(model, task, planner, seed=0)
        result = collect_episodes(env, policy, num_episodes=4, seed=100)
    finally:
        env.close()
    mpc_return = float(np.mean(result.episode_returns))
    assert mpc_return > -70, (mpc_return, random_return)
    assert mpc_return > random_return + 30


def test_active_mask_imagines_only_active_rows_and_keeps_their_actions():
    """Idle episodes cost no imagination, and the active ones plan exactly as without a mask."""
    obs, objective, _ = _quadratic_setup(5, seed=3)
    seen: list[int] = []

    def counting(start_obs, seqs):
        seen.append(start_obs.shape[0])
        return objective(start_obs, seqs)

    mask = torch.tensor([True, False, True, True, False])
    for make in (
        lambda: RandomShooting(64, 3, [-1, -1], [1, 1], seed=4, warm_start=True, objective=counting),
        lambda: CEM(64, 3, [-1, -1], [1, 1], num_iters=3, num_elites=8, alpha=0.8, seed=4, warm_start=True,
                    objective=counting),
    ):
        full, part = make(), make()
        for _ in range(3):  # several calls: the warm-start memory must stay aligned too
            seen.clear()
            a_full = full.plan(obs)
            assert set(seen) == {5}
            seen.clear()
            a_part = part.plan(obs, active=mask)
            assert set(seen) == {3}  # the objective never saw the two idle rows
            torch.testing.assert_close(a_part[mask], a_full[mask], rtol=0, atol=0)
            assert torch.all(a_part.abs() <= 1.0)  # idle rows still get valid actions
        seen.clear()
        idle = make().plan(obs, active=np.zeros(5, bool))
        assert seen == [] and idle.shape == (5, 2) and torch.all(idle.abs() <= 1.0)
    rs = RandomShooting(8, 2, [-1, -1], [1, 1], seed=0, objective=objective)
    with pytest.raises(ValueError, match="active"):
        rs.plan(obs, active=torch.ones(4, dtype=torch.bool))
    with pytest.raises(TypeError, match="active"):
        rs.plan(obs, active=torch.ones(5))
    with pytest.raises(ValueError, match=r"\(3, 8\)"):
        rs.plan(obs, lambda o, a: torch.zeros(5, 8), active=mask)


def test_mpc_collection_plans_only_recording_envs_with_the_same_episodes():
    """collect_episodes hands MPC its active mask; the recorded episodes do not change."""
    from mbrl_lib.data import collect_episodes, make_vector_env
    from mbrl_lib.envs import get_task
    from mbrl_lib.models import DynamicsModel

    env_id = "mbrl_lib/Obstacles-v0"
    task = get_task(env_id)
    model = DynamicsModel(4, 2, ensemble_size=2, hidden_sizes=(32, 32), seed=0)
    rows: list[int] = []

    class CountingModel:
        # forwards the model's interface and records how many episodes each call imagines
        def __init__(self, inner):
            self.inner = inner

        def __getattr__(self, name):
            return getattr(self.inner, name)

        def predict_members(self, obs, act, **kw):
            rows.append(obs.shape[1])
            return self.inner.predict_members(obs, act, **kw)

    def run(mask_aware: bool):
        rows.clear()
        planner = RandomShooting(50, 4, task.act_low, task.act_high, seed=1)
        policy = MPCPolicy(CountingModel(model), task, planner, seed=1, chunk_size=None)
        pi = policy if mask_aware else (lambda obs: policy(obs))
        env = make_vector_env(env_id, 3)
        try:
            out = collect_episodes(env, pi, num_episodes=4, seed=7)
        finally:
            env.close()
        return out, sorted(set(rows))

    with_mask, sizes_mask = run(True)
    without, sizes_all = run(False)
    # 3 envs, 4 episodes: once the 4th episode has started, two envs idle until it ends
    assert sizes_all == [3 * 50]
    assert min(sizes_mask) < 3 * 50 and max(sizes_mask) == 3 * 50
    for f in with_mask.transitions:
        np.testing.assert_array_equal(with_mask.transitions[f], without.transitions[f])


def test_cem_refits_rebuilt_from_the_recorded_scores_are_cems_own():
    # The book draws CEM's iterations from what its objective saw (mbrl_lib.planning.trace):
    # with alpha = 1 every refit is the elites' mean and std, so the last rebuilt refit must be
    # the planner's final distribution, for each of several planning problems, and each
    # iteration's elites must be the top scores of that iteration.
    from mbrl_lib.planning.trace import ScoreRecorder, cem_refits

    target = torch.tensor([0.3, -0.6])
    recorder = ScoreRecorder(lambda start_obs, actions: -((actions - target) ** 2).sum((-1, -2)))
    cem = CEM(40, 3, [-1.0, -1.0], [1.0, 1.0], num_iters=4, num_elites=6, alpha=1.0, seed=3)
    cem.plan(torch.zeros(2, 1), recorder)
    assert len(recorder.calls) == 4 and recorder.calls[0][0].shape == (2, 40, 3, 2)
    for problem in (0, 1):
        refits = cem_refits(recorder.calls, num_elites=6, problem=problem)
        assert torch.allclose(refits[-1]["mean"], cem.last_mean[problem])
        assert torch.allclose(refits[-1]["std"], cem.last_std[problem])
        for it in refits:
            assert int(it["elite"].sum()) == 6
            assert it["scores"][it["elite"]].min() >= it["scores"][~it["elite"]].max()


def test_draw_gaussian_ellipse_is_the_one_sigma_box_of_the_gaussian():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from mbrl_lib.experiments.plots import draw_gaussian_ellipse

    fig, ax = plt.subplots()
    patch = draw_gaussian_ellipse(ax, torch.tensor([0.2, -0.1]), torch.tensor([0.05, 0.3]), ec="red")
    assert patch in ax.patches and not patch.get_fill()
    assert patch.center == (pytest.approx(0.2), pytest.approx(-0.1))
    assert (patch.width, patch.height) == (pytest.approx(0.1), pytest.approx(0.6))
    plt.close(fig)
