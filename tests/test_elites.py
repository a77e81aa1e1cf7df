"""MBPO's model selection pieces: held-out early stopping per member, elites, and rollouts that
draw from the elites only (the MBPO paper's released configuration: 7 members, 5 elites chosen by
held-out loss, stop when no member improves by more than 1%)."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from test_mbpo import ACT_DIM, OBS_DIM, ShiftModel, Task

from mbrl_lib.agents import branch_rollouts
from mbrl_lib.models import DynamicsModel


def _data(n: int = 600, seed: int = 0) -> dict[str, np.ndarray]:
    rng = np.random.default_rng(seed)
    obs = rng.standard_normal((n, OBS_DIM)).astype(np.float32)
    act = rng.uniform(-1, 1, (n, ACT_DIM)).astype(np.float32)
    nxt = obs + 0.1 * np.tanh(obs[:, ::-1]) + 0.2 * act.sum(1, keepdims=True)
    return {"obs": obs, "act": act, "next_obs": nxt.astype(np.float32)}


def _model(seed: int = 0, members: int = 4) -> DynamicsModel:
    data = _data()
    m = DynamicsModel(OBS_DIM, ACT_DIM, ensemble_size=members, hidden_sizes=(32, 32), seed=seed, learning_rate=3e-3)
    m.update_normalizer(data["obs"], data["act"], data["next_obs"])
    return m


# ----------------------------------------------------------------------------- elites
def test_select_elites_keeps_the_lowest_held_out_losses():
    m = _model(members=7)
    assert m.elite_indices == list(range(7))                     # all, until chosen
    assert m.select_elites(5, [0.3, 0.1, 0.7, 0.2, 0.9, 0.1, 0.4]) == [0, 1, 3, 5, 6]
    with pytest.raises(ValueError, match="exceeds"):
        m.select_elites(8, [0.0] * 7)
    with pytest.raises(ValueError, match="entries"):
        m.select_elites(2, [0.0] * 6)
    with pytest.raises(ValueError, match="member indices"):
        m.set_elites([7])
    m.set_elites(None)
    assert m.elite_indices == list(range(7))


def test_elites_travel_with_the_state_and_old_states_load_with_all_members():
    m = _model(members=5)
    m.set_elites([0, 2, 4])
    state = m.state_dict()
    fresh = _model(seed=1, members=5)
    fresh.load_state_dict(state)
    assert fresh.elite_indices == [0, 2, 4]
    old = {k: v for k, v in state.items() if k != "elite_mask"}   # a checkpoint from before elites
    fresh.load_state_dict(old)
    assert fresh.elite_indices == [0, 1, 2, 3, 4]


# ----------------------------------------------------------------------------- early stopping
def test_member_early_stopping_restores_each_member_to_its_own_best():
    data = _data()
    m = _model()
    fit = m.train_steps(data, num_steps=400, batch_size=64, generator=0, val_fraction=0.25,
                        eval_every=20, early_stopping="member")
    val = {k: v[fit.val_indices] for k, v in data.items()}
    losses = np.array(fit.member_val_losses)                     # (evaluations, members)
    # each member's best is the minimum of its own curve, reached at its own step
    assert np.allclose(fit.member_best_val_losses, losses.min(0))
    steps = [fit.val_steps[i] for i in losses.argmin(0)]
    assert fit.member_best_steps == steps
    # the weights now in the model are those best ones, member by member
    assert np.allclose(m.evaluate(val), fit.member_best_val_losses, rtol=1e-5, atol=1e-7)
    assert fit.best_val_loss == pytest.approx(np.mean(fit.member_best_val_losses))


@pytest.mark.slow  # trains until the early stop (a few thousand steps)
def test_member_patience_stops_when_no_member_improves_by_the_margin():
    data = _data()
    fit = _model().train_steps(data, num_steps=20_000, batch_size=64, generator=0, val_fraction=0.25,
                               eval_every=25, early_stopping="member", patience=3, min_improvement=0.01)
    assert fit.stopped_early and fit.num_steps < 20_000
    losses = np.array(fit.member_val_losses)
    # in the last 3 evaluations no member beat its best before them by more than 1%
    before = losses[:-3].min(0)
    assert np.all(losses[-3:] >= before * 0.99)
    # and the evaluation just before those three was an improvement of some member
    assert np.any(losses[-4] < losses[:-4].min(0) * 0.99)


def test_the_held_out_split_can_be_capped():
    fit = _model().train_steps(_data(), num_steps=10, batch_size=32, generator=0, val_fraction=0.2, val_max_rows=50)
    assert fit.val_size == 50 and fit.train_size == 550
    with pytest.raises(ValueError, match="early_stopping"):
        _model().train_steps(_data(), num_steps=1, batch_size=8, val_fraction=0.2, early_stopping="best")


def test_mean_early_stopping_is_unchanged_by_the_new_options():
    # the default path gives exactly what it gave before: same losses, same restored weights
    data = _data()
    a, b = _model(), _model()
    fa = a.train_steps(data, num_steps=200, batch_size=64, generator=0, val_fraction=0.25, eval_every=20)
    fb = b.train_steps(data, num_steps=200, batch_size=64, generator=0, val_fraction=0.25, eval_every=20,
                       early_stopping="mean", min_improvement=0.0)
    assert fa.losses == fb.losses and fa.best_step == fb.best_step
    assert all(torch.equal(x, y) for x, y in zip(a.state_dict().values(), b.state_dict().values(), strict=True))


# ----------------------------------------------------------------------------- rollouts
class EliteShiftModel(ShiftModel):
    def __init__(self, offsets, elites):
        super().__init__(offsets)
        self.elite_indices = list(elites)


def test_random_member_rollouts_draw_from_the_elites_only():
    model = EliteShiftModel([0.0, 1.0, 2.0, 3.0, 4.0, 5.0, 6.0], elites=[0, 2, 3, 5, 6])
    gen = torch.Generator().manual_seed(0)
    out = branch_rollouts(model, Task(), lambda o: torch.zeros(len(o), ACT_DIM), torch.zeros(5000, OBS_DIM), 1, gen)
    counts = torch.bincount(out["next_obs"][:, 0].round().long(), minlength=7)
    assert counts.tolist() == [1000, 0, 1000, 1000, 0, 1000, 1000]    # the 5 elites, evenly
    assert model.calls == [(7, 1000, OBS_DIM)]                         # still one call for all


def test_mean_rollouts_average_the_elites_only():
    model = EliteShiftModel([0.0, 1.0, 2.0, 10.0], elites=[0, 2])
    out = branch_rollouts(model, Task(), lambda o: torch.zeros(len(o), ACT_DIM), torch.zeros(4, OBS_DIM), 1,
                          torch.Generator().manual_seed(0), member="mean")
    assert torch.allclose(out["next_obs"][:, 0], torch.full((4,), 1.0))   # (0 + 2) / 2
