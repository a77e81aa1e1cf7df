"""Tests of the planners past the assignments: colored noise, iCEM and MPPI.

Each planner is checked on known objectives (a quadratic with its optimum inside the box, and
a two-bump function whose higher bump is narrow), against its update rule written out here
independently from the recorded candidates, and for the shared planner contract: bounds,
warm start, active masks, seeds.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from test_planning import (
    RecordingObjective as Recording,  # keeps every (candidates, returns) scored
)

from mbrl_lib.errors import NumericalError
from mbrl_lib.planning import CEM, ICEM, MPPI, RandomShooting, colored_noise

# ----------------------------------------------------------------------------- objectives


def quadratic(target: torch.Tensor):
    """Return -sum_t ||a_t - target_t||^2 of each candidate; (P, K, H, A) -> (P, K).

    ``target``: (H, A) for every episode, or (P, H, A) one per episode.
    """
    t = target if target.dim() == 2 else target.unsqueeze(1)

    def objective(obs, actions):
        return -((actions - t.to(actions.dtype)) ** 2).sum(dim=(-1, -2))

    return objective


def two_bumps(obs, actions):
    """1-D, H = 1: a narrow high bump at 0.6 and a broad lower one at -0.5."""
    a = actions[..., 0, 0]
    return torch.exp(-((a - 0.6) ** 2) / 0.005) + 0.6 * torch.exp(-((a + 0.5) ** 2) / 0.2)


# ----------------------------------------------------------------------------- colored noise


@pytest.mark.parametrize("horizon", [1, 2, 7, 16])
@pytest.mark.parametrize("beta", [0.0, 1.0, 2.0, 2.5])
def test_colored_noise_has_unit_variance_at_every_step(horizon, beta):
    g = torch.Generator().manual_seed(0)
    x = colored_noise((40_000,), horizon, beta, generator=g, dtype=torch.float64)
    assert x.shape == (40_000, horizon)
    np.testing.assert_allclose(x.mean(0).numpy(), 0.0, atol=0.03)
    np.testing.assert_allclose(x.var(0).numpy(), 1.0, atol=0.04)


def test_white_noise_is_uncorrelated_and_colored_noise_is_smooth():
    g = torch.Generator().manual_seed(1)
    H = 12
    white = colored_noise((40_000,), H, 0.0, generator=g, dtype=torch.float64)
    cov = torch.cov(white.T)
    np.testing.assert_allclose(cov.numpy(), np.eye(H), atol=0.04)  # independent steps
    lag1 = []
    for beta in (0.0, 1.0, 2.0, 3.0):
        x = colored_noise((20_000,), H, beta, generator=g, dtype=torch.float64)
        lag1.append(float((x[:, 1:] * x[:, :-1]).mean()))
    assert abs(lag1[0]) < 0.03
    assert all(b > a + 0.1 for a, b in zip(lag1, lag1[1:], strict=False)), lag1  # smoother with beta


def test_colored_noise_is_seeded_and_checks_its_arguments():
    a = colored_noise((3, 4), 8, 2.0, generator=torch.Generator().manual_seed(5))
    b = colored_noise((3, 4), 8, 2.0, generator=torch.Generator().manual_seed(5))
    assert a.shape == (3, 4, 8) and a.dtype == torch.float32 and torch.equal(a, b)
    with pytest.raises(ValueError, match="horizon"):
        colored_noise((2,), 0, 1.0)
    with pytest.raises(ValueError, match="beta"):
        colored_noise((2,), 4, -1.0)
    with pytest.raises(ValueError, match="beta"):
        colored_noise((2,), 4, math.nan)


# ----------------------------------------------------------------------------- iCEM


def test_icem_finds_the_quadratic_optimum():
    # Smooth targets (a ramp over the horizon per episode), the kind of plan colored noise suits.
    P, H = 8, 4
    rng = np.random.default_rng(0)
    start, slope = rng.uniform(-0.6, 0.6, size=(P, 1, 1, 2)), rng.uniform(-0.1, 0.1, size=(P, 1, 1, 2))
    targets = torch.as_tensor(start + slope * np.arange(H).reshape(1, 1, H, 1))
    objective = quadratic(targets[:, 0])
    obs = torch.zeros(P, 2, dtype=torch.float64)
    icem = ICEM(120, H, num_iters=5, num_elites=10, act_low=[-1, -1], act_high=[1, 1],
                seed=0, objective=objective, warm_start=False)
    action = icem.plan(obs)
    # 416 candidates (120 shrinking by 1.25 five times, kept elites, the mean) instead of the
    # 600 of CEM with the same N and iterations
    assert icem.last_evaluations == icem.evaluations_per_decision(warm=False) == 416
    plan_return = objective(obs, icem.last_plan.unsqueeze(1)).squeeze(1)  # 0 at the optimum
    assert plan_return.min() > -0.05, plan_return
    assert (action - targets[:, 0, 0]).norm(dim=1).max() < 0.25
    # a uniform random plan is far worse: the search did the work
    uniform = torch.rand(P, 1, H, 2, generator=torch.Generator().manual_seed(0), dtype=torch.float64) * 2 - 1
    assert objective(obs, uniform).squeeze(1).max() < plan_return.min() - 0.2


def test_icem_finds_the_narrow_higher_bump():
    obs = torch.zeros(4, 1, dtype=torch.float64)
    icem = ICEM(200, 1, num_iters=4, num_elites=10, act_low=[-1], act_high=[1], seed=3,
                objective=two_bumps, warm_start=False, noise_beta=0.0)
    action = icem.plan(obs)
    np.testing.assert_allclose(action.squeeze(1).numpy(), 0.6, atol=0.03)


def test_icem_update_rules_from_the_recorded_candidates():
    P, H, N, J, M = 3, 5, 60, 10, 4
    target = torch.full((H, 2), 0.25, dtype=torch.float64)
    rec = Recording(quadratic(target))
    icem = ICEM(N, H, num_iters=M, num_elites=J, act_low=[-1, -0.5], act_high=[1, 0.5],
                seed=1, objective=rec, warm_start=True, keep_elites=0.3, alpha=0.9)
    obs = torch.zeros(P, 2, dtype=torch.float64)
    action = icem.plan(obs)
    # 2. the population shrinks: N_i = max(round(N * 1.25^-i), 2J), plus 3 kept elites from i = 1
    # on, plus the mean at the last iteration
    kept = round(0.3 * J)
    sizes = [seqs.shape[1] for seqs, _ in rec.seen]
    expected = [max(round(N * 1.25 ** -i), 2 * J) + (kept if i else 0) + (1 if i == M - 1 else 0)
                for i in range(M)]
    assert sizes == expected
    assert icem.last_evaluations == sum(expected) == icem.evaluations_per_decision(warm=False)
    for seqs, _ in rec.seen:  # within the bounds
        assert (seqs[..., 0].abs() <= 1).all() and (seqs[..., 1].abs() <= 0.5).all()
    # 3. the best `kept` elites of iteration i are candidates of iteration i + 1
    for (prev, prev_ret), (nxt, _) in zip(rec.seen, rec.seen[1:], strict=False):
        top = prev_ret.topk(kept, dim=1).indices
        carried = prev[torch.arange(P)[:, None], top]
        n_new = nxt.shape[1] - kept - (1 if nxt is rec.seen[-1][0] else 0)
        torch.testing.assert_close(nxt[:, n_new:n_new + kept], carried, rtol=0, atol=0)
    # 5. the executed action is the first action of the best candidate seen in any iteration
    all_seqs = torch.cat([s for s, _ in rec.seen], dim=1)
    all_ret = torch.cat([r for _, r in rec.seen], dim=1)
    best = all_seqs[torch.arange(P), all_ret.argmax(dim=1)]
    torch.testing.assert_close(action, best[:, 0], rtol=0, atol=0)
    torch.testing.assert_close(icem.last_best_returns, all_ret.max(dim=1).values.float())
    # the final mean is scored at the last iteration
    torch.testing.assert_close(rec.seen[-1][0][:, -1], _mean_before_last_refit(rec, J, 0.9, P, H))


def _mean_before_last_refit(rec, J, alpha, P, H):
    """Replay the refits of the recorded iterations except the last: the mean scored last."""
    mean = torch.zeros(P, H, 2, dtype=torch.float64)  # the box's middle
    for seqs, ret in rec.seen[:-1]:
        elites = seqs[torch.arange(P)[:, None], ret.topk(J, dim=1).indices]
        mean = torch.lerp(mean, elites.mean(1), alpha)
    return mean


def test_icem_warm_start_shifts_the_mean_and_the_kept_elites():
    # Wide bounds and a small restart std: no sample is clipped, so their mean is the centre.
    P, H, J = 2, 4, 10
    rec = Recording(quadratic(torch.linspace(-0.6, 0.6, H).view(H, 1).expand(H, 2)))
    icem = ICEM(50, H, num_iters=3, num_elites=J, act_low=[-5, -5], act_high=[5, 5], seed=2,
                objective=rec, init_std=0.05)
    obs = torch.zeros(P, 2, dtype=torch.float64)
    icem.plan(obs)
    kept_last = rec.seen[-1][0][torch.arange(P)[:, None], rec.seen[-1][1].topk(3, dim=1).indices]
    mean_last = icem.last_mean.clone()
    n_first = len(rec.seen)
    icem.plan(obs)
    first = rec.seen[n_first][0]  # the next decision's first iteration
    assert first.shape[1] == 50 + 3  # N samples and the 3 shifted elites
    shifted = torch.cat([kept_last[:, :, 1:], torch.zeros(P, 3, 1, 2, dtype=torch.float64)], dim=2)
    torch.testing.assert_close(first[:, 50:], shifted, rtol=0, atol=0)
    # its samples spread around the shifted mean
    expected_mean = torch.cat([mean_last[:, 1:], torch.zeros(P, 1, 2, dtype=torch.float64)], dim=1)
    torch.testing.assert_close(first[:, :50].mean(1), expected_mean, rtol=0, atol=0.03)
    # after reset() the next decision starts cold
    icem.reset()
    n = len(rec.seen)
    icem.plan(obs)
    assert rec.seen[n][0].shape[1] == 50


# ----------------------------------------------------------------------------- MPPI


def test_mppi_update_is_the_exponentially_weighted_mean():
    P, K, H = 3, 40, 4
    rec = Recording(quadratic(torch.full((H, 2), 0.3, dtype=torch.float64)))
    mppi = MPPI(K, H, [-1, -1], [1, 1], temperature=0.5, num_iters=2, seed=0, objective=rec,
                noise_beta=1.0)
    action = mppi.plan(torch.zeros(P, 2, dtype=torch.float64))
    assert [s.shape[1] for s, _ in rec.seen] == [K, K]
    assert mppi.evaluations_per_decision() == 2 * K
    plan = torch.zeros(P, H, 2, dtype=torch.float64)
    for seqs, ret in rec.seen:
        w = torch.exp((ret - ret.max(1, keepdim=True).values) / 0.5)  # eq. (1)
        w = w / w.sum(1, keepdim=True)
        plan = (w[:, :, None, None] * seqs).sum(1)  # eq. (2)
    torch.testing.assert_close(mppi.last_plan, plan, rtol=1e-6, atol=1e-9)
    torch.testing.assert_close(action, plan[:, 0], rtol=1e-6, atol=1e-9)
    torch.testing.assert_close(mppi.last_weights.sum(1), torch.ones(P, dtype=torch.float32))


def test_mppi_temperature_moves_from_the_best_sample_to_the_plain_mean():
    P, K, H = 2, 64, 3
    obs = torch.zeros(P, 2, dtype=torch.float64)
    for temperature, check in ((1e-6, "best"), (1e6, "mean")):
        rec = Recording(quadratic(torch.full((H, 2), 0.5, dtype=torch.float64)))
        mppi = MPPI(K, H, [-1, -1], [1, 1], temperature=temperature, seed=4, objective=rec)
        mppi.plan(obs)
        seqs, ret = rec.seen[-1]
        if check == "best":
            want = seqs[torch.arange(P), ret.argmax(1)]
        else:
            want = seqs.mean(1)
        torch.testing.assert_close(mppi.last_plan, want, rtol=0, atol=1e-6)


def test_mppi_converges_on_the_quadratic_and_warm_starts_by_shifting():
    P, H = 4, 5
    target = torch.full((H, 2), -0.4, dtype=torch.float64)
    mppi = MPPI(256, H, [-1, -1], [1, 1], temperature=0.2, num_iters=6, seed=1,
                objective=quadratic(target))
    obs = torch.zeros(P, 2, dtype=torch.float64)
    action = mppi.plan(obs)
    assert (action + 0.4).abs().max() < 0.15
    # Warm start: the next decision perturbs the previous plan shifted one step (its last
    # action the middle). Wide bounds and small noise: no clipping, so the samples' mean is it.
    rec = Recording(quadratic(target))
    mppi = MPPI(256, H, [-5, -5], [5, 5], noise_std=0.05, temperature=0.2, seed=2, objective=rec)
    mppi.plan(obs)
    previous = mppi.last_plan.clone()
    mppi.plan(obs)
    centre = torch.cat([previous[:, 1:], torch.zeros(P, 1, 2, dtype=torch.float64)], dim=1)
    torch.testing.assert_close(rec.seen[1][0].mean(1), centre, rtol=0, atol=0.02)


def test_mppi_ignores_diverged_candidates_and_inactive_rows():
    P, K, H = 3, 16, 2

    def objective(obs, actions):
        ret = -(actions**2).sum(dim=(-1, -2))
        ret[:, :4] = torch.nan  # four diverged candidates per episode
        return ret

    mppi = MPPI(K, H, [-1, -1], [1, 1], temperature=0.1, seed=0, objective=objective)
    action = mppi.plan(torch.zeros(P, 2), active=torch.tensor([True, False, True]))
    assert torch.isfinite(action).all()
    assert mppi.total_nonfinite == 8  # two active episodes x 4
    w = mppi.last_weights
    assert (w[[0, 2], :4] == 0).all() and torch.isfinite(w).all()
    torch.testing.assert_close(w[1], torch.full((K,), 1.0 / K))  # inactive: uniform, no NaN

    def hopeless(obs, actions):
        return torch.full(actions.shape[:2], torch.nan, dtype=actions.dtype)

    with pytest.raises(NumericalError, match="NaN or infinite"):
        MPPI(K, H, [-1, -1], [1, 1], seed=0, objective=hopeless).plan(torch.zeros(1, 2))


# ----------------------------------------------------------------------------- both


@pytest.mark.parametrize("cls", [ICEM, MPPI])
def test_planner_is_deterministic_given_its_seed_and_active_rows_keep_their_actions(cls):
    obj = quadratic(torch.full((3, 2), 0.2, dtype=torch.float64))
    obs = torch.zeros(4, 2, dtype=torch.float64)

    def make(seed):
        if cls is ICEM:
            return ICEM(40, 3, [-1, -1], [1, 1], num_iters=3, num_elites=6, seed=seed, objective=obj)
        return MPPI(40, 3, [-1, -1], [1, 1], num_iters=2, seed=seed, objective=obj)

    a, b, c = make(7), make(7), make(8)
    for _ in range(3):
        xa, xb, xc = a.plan(obs), b.plan(obs), c.plan(obs)
        assert torch.equal(xa, xb)
    assert not torch.equal(xa, xc)
    full, part = make(9), make(9)
    mask = torch.tensor([True, False, True, True])
    for _ in range(2):
        xf, xp = full.plan(obs), part.plan(obs, active=mask)
        torch.testing.assert_close(xf[mask], xp[mask], rtol=0, atol=0)


def test_planners_report_their_candidates_per_decision():
    assert RandomShooting(100, 5, [-1], [1]).evaluations_per_decision() == 100
    assert CEM(100, 5, [-1], [1], num_iters=4, num_elites=10, alpha=1.0).evaluations_per_decision() == 400
    assert MPPI(100, 5, [-1], [1], num_iters=3).evaluations_per_decision() == 300
    icem = ICEM(100, 5, [-1], [1], num_iters=3, num_elites=10, population_decay=2.0, keep_elites=0.5)
    # 100 + max(50, 20) + max(25, 20), 5 kept elites at iterations 1, 2 and (warm) 0, the mean
    assert icem.evaluations_per_decision(warm=False) == 100 + 50 + 25 + 5 * 2 + 1
    assert icem.evaluations_per_decision(warm=True) == 100 + 50 + 25 + 5 * 3 + 1


def test_bad_arguments_name_the_problem():
    with pytest.raises(ValueError, match="num_elites"):
        ICEM(10, 3, [-1], [1], num_iters=2, num_elites=11)
    with pytest.raises(ValueError, match="population_decay"):
        ICEM(10, 3, [-1], [1], num_iters=2, num_elites=2, population_decay=0.5)
    with pytest.raises(ValueError, match="keep_elites"):
        ICEM(10, 3, [-1], [1], num_iters=2, num_elites=2, keep_elites=1.5)
    with pytest.raises(ValueError, match="noise_beta"):
        ICEM(10, 3, [-1], [1], num_iters=2, num_elites=2, noise_beta=-1.0)
    with pytest.raises(ValueError, match="temperature"):
        MPPI(10, 3, [-1], [1], temperature=0.0)
    with pytest.raises(ValueError, match="noise_std"):
        MPPI(10, 3, [-1, -1], [1, 1], noise_std=[0.1, -0.1])
    with pytest.raises(TypeError, match="num_iters"):
        MPPI(10, 3, [-1], [1], num_iters=1.5)
