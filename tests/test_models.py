"""Tests of mbrl_lib.models: normalizer, fused ensemble, dynamics model, training, evaluation."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from torch import nn

from mbrl_lib.models import (
    DynamicsModel,
    EnsembleMLP,
    Normalizer,
    TrainResult,
    bound_logvar,
    open_loop_error,
)
from mbrl_lib.models.ensemble import ensemble_baddbmm, split_factor

OBS, ACT = 4, 2


def linear_matrices() -> tuple[np.ndarray, np.ndarray]:
    """A (OBS, OBS) near the identity and B (ACT, OBS), the same for every data set."""
    rng = np.random.default_rng(0)
    return np.eye(OBS) + 0.05 * rng.normal(size=(OBS, OBS)), 0.3 * rng.normal(size=(ACT, OBS))


def linear_system(n: int = 2000, seed: int = 0) -> dict[str, np.ndarray]:
    """s' = A s + B a with a stable A: a tiny data set a small MLP can fit almost exactly."""
    a_mat, b_mat = linear_matrices()
    rng = np.random.default_rng(seed + 100)
    obs = rng.normal(size=(n, OBS)) * np.array([1.0, 2.0, 0.5, 3.0])
    act = rng.uniform(-1, 1, size=(n, ACT))
    nxt = obs @ a_mat.T + act @ b_mat
    return {"obs": obs.astype(np.float32), "act": act.astype(np.float32),
            "next_obs": nxt.astype(np.float32)}


def small_model(**kw) -> DynamicsModel:
    args = dict(obs_dim=OBS, act_dim=ACT, ensemble_size=3, hidden_sizes=(32, 32), seed=0)
    args.update(kw)
    return DynamicsModel(**args)


def fitted_model(data: dict[str, np.ndarray] | None = None, **kw) -> DynamicsModel:
    data = linear_system(500) if data is None else data
    m = small_model(**kw)
    m.update_normalizer(data["obs"], data["act"], data["next_obs"])
    return m


class FakeBuffer:
    """Duck-typed replay buffer: only .all() is used."""

    def __init__(self, data: dict[str, np.ndarray]):
        self._data = data

    def all(self) -> dict[str, np.ndarray]:
        return dict(self._data)


# ---------------------------------------------------------------------------- normalizer
def test_normalizer_is_per_component_and_round_trips():
    d = linear_system(1000)
    nz = Normalizer(OBS, ACT)
    nz.fit(d["obs"], d["act"], d["next_obs"])
    np.testing.assert_allclose(nz.obs_mean.numpy(), d["obs"].mean(0), atol=1e-5)
    np.testing.assert_allclose(nz.obs_std.numpy(), d["obs"].std(0), rtol=1e-5)
    np.testing.assert_allclose(nz.delta_std.numpy(), (d["next_obs"] - d["obs"]).std(0), rtol=1e-4)
    assert nz.obs_std.shape == (OBS,) and nz.act_std.shape == (ACT,)
    assert len(set(np.round(nz.obs_std.numpy(), 3))) == OBS  # vector, not one scalar
    x = torch.as_tensor(d["obs"][:50])
    z = nz.normalize(x, "obs")
    assert abs(float(z.mean())) < 0.5
    torch.testing.assert_close(nz.unnormalize(z, "obs"), x, atol=1e-5, rtol=1e-5)
    dl = torch.as_tensor(d["next_obs"][:50] - d["obs"][:50])
    torch.testing.assert_close(nz.unnormalize_delta(nz.normalize_delta(dl)), dl, atol=1e-5, rtol=1e-5)
    a = torch.as_tensor(d["act"][:7])
    torch.testing.assert_close(nz.unnormalize(nz.normalize_act(a), "act"), a, atol=1e-6, rtol=1e-6)
    # the text's formula exactly: (x - mu) / (sigma + eps)
    torch.testing.assert_close(z, (x - nz.obs_mean) / (nz.obs_std + nz.eps))


def test_normalizer_zero_spread_component_stays_finite():
    d = linear_system(200)
    d["obs"][:, 1] = 3.0          # a constant state component ...
    d["next_obs"][:, 1] = 3.0     # ... that never changes: its delta has zero spread too
    nz = Normalizer(OBS, ACT)
    nz.fit(torch.as_tensor(d["obs"]), torch.as_tensor(d["act"]), torch.as_tensor(d["next_obs"]))
    off = torch.as_tensor(d["obs"][:5]).clone()
    off[:, 1] = 3.5
    z = nz.normalize_obs(off)
    assert torch.isfinite(z).all()
    assert float(z[:, 1].abs().max()) < 1.0    # centred, not divided by eps
    assert torch.isfinite(nz.normalize_delta(torch.zeros(3, OBS))).all()


def test_normalizer_is_in_the_models_state_dict():
    m = fitted_model()
    sd = m.state_dict()
    for k in ("obs_mean", "obs_std", "act_mean", "act_std", "delta_mean", "delta_std", "fitted"):
        assert f"normalizer.{k}" in sd
    m2 = small_model(seed=1)
    assert not m2.normalizer.is_fitted
    m2.load_state_dict(sd)
    assert m2.normalizer.is_fitted
    torch.testing.assert_close(m2.normalizer.delta_std, m.normalizer.delta_std)


def test_normalizer_rejects_bad_input():
    nz = Normalizer(OBS, ACT)
    with pytest.raises(ValueError, match="obs"):
        nz.fit(np.zeros((10, OBS + 1)), np.zeros((10, ACT)), np.zeros((10, OBS)))
    with pytest.raises(ValueError, match="same number of rows"):
        nz.fit(np.zeros((10, OBS)), np.zeros((9, ACT)), np.zeros((10, OBS)))
    with pytest.raises(ValueError, match="NaN"):
        nz.fit(np.full((3, OBS), np.nan), np.zeros((3, ACT)), np.zeros((3, OBS)))
    with pytest.raises(ValueError, match="kind"):
        nz.normalize(torch.zeros(OBS), "state")


# ---------------------------------------------------------------------------- ensemble
def _separate_members(net: EnsembleMLP, act: type[nn.Module]) -> list[nn.Sequential]:
    """nn.Linear-based copies of each member with the same weights."""
    members = []
    for e in range(net.ensemble_size):
        mods: list[nn.Module] = []
        for i, layer in enumerate(net.layers):
            lin = nn.Linear(layer.in_dim, layer.out_dim)
            with torch.no_grad():
                lin.weight.copy_(layer.weight[e].T)
                lin.bias.copy_(layer.bias[e, 0])
            mods.append(lin)
            if i < len(net.layers) - 1:
                mods.append(act())
        members.append(nn.Sequential(*mods))
    return members


@pytest.mark.parametrize("activation,act_cls", [("relu", nn.ReLU), ("tanh", nn.Tanh),
                                                ("silu", nn.SiLU), ("elu", nn.ELU)])
def test_fused_ensemble_equals_loop_of_linear_members(activation, act_cls):
    torch.manual_seed(0)
    net = EnsembleMLP(4, 7, 5, (16, 12), activation=activation)
    members = _separate_members(net, act_cls)
    x = torch.randn(4, 9, 7)
    out = net(x)
    ref = torch.stack([m(x[e]) for e, m in enumerate(members)])
    torch.testing.assert_close(out, ref, atol=1e-5, rtol=1e-5)
    with torch.no_grad():   # the in-place activation path
        torch.testing.assert_close(net(x), ref, atol=1e-5, rtol=1e-5)
    # gradients of the same loss agree member by member
    w = torch.randn_like(out)
    (out * w).sum().backward()
    (ref * w).sum().backward()
    for e, m in enumerate(members):
        lins = [mod for mod in m if isinstance(mod, nn.Linear)]
        for layer, lin in zip(net.layers, lins, strict=True):
            torch.testing.assert_close(layer.weight.grad[e], lin.weight.grad.T, atol=1e-5, rtol=1e-5)
            torch.testing.assert_close(layer.bias.grad[e, 0], lin.bias.grad, atol=1e-5, rtol=1e-5)


def test_forward_shared_equals_forward_on_copies():
    torch.manual_seed(1)
    net = EnsembleMLP(3, 6, 4, (10,), gaussian=True)
    x = torch.randn(8, 6)
    mean_s, lv_s = net.forward_shared(x)
    mean, lv = net(x.expand(3, 8, 6))
    torch.testing.assert_close(mean_s, mean, atol=1e-6, rtol=1e-6)
    torch.testing.assert_close(lv_s, lv, atol=1e-6, rtol=1e-6)
    assert mean_s.shape == (3, 8, 4)


def test_row_blocks_for_thread_balance_give_the_same_result():
    torch.manual_seed(2)
    b, x, w = torch.randn(3, 1, 5), torch.randn(3, 64, 7), torch.randn(3, 7, 5)
    ref = torch.baddbmm(b, x, w)
    torch.testing.assert_close(ensemble_baddbmm(b, x, w, k=2), ref, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(ensemble_baddbmm(b, x, w, k=4), ref, atol=1e-5, rtol=1e-5)
    assert split_factor(3, 64, torch.device("cpu")) == 1     # 1 thread here: nothing to balance
    m = fitted_model(gaussian=True)
    obs, act = torch.randn(3, 64, OBS), torch.randn(3, 64, ACT)
    ref_mean = m.predict_members(obs, act)
    ref_sample = m.predict_members(obs, act, sample=True, generator=torch.Generator().manual_seed(0))
    x_in = torch.randn(3, 64, OBS + ACT)
    with torch.no_grad():
        ref_fwd = m.ensemble(x_in)[0]
    # row chunks (all layers per chunk) give the same result as one pass
    m.inference_chunk_rows = 16
    torch.testing.assert_close(m.predict_members(obs, act), ref_mean, atol=1e-5, rtol=1e-5)
    torch.testing.assert_close(
        m.predict_members(obs, act, sample=True, generator=torch.Generator().manual_seed(0)),
        ref_sample, atol=1e-5, rtol=1e-5)
    m.inference_chunk_rows = None
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(2)
        assert split_factor(3, 64, torch.device("cpu")) == 2
        assert split_factor(3, 63, torch.device("cpu")) == 1 and split_factor(4, 64, torch.device("cpu")) == 1
        torch.testing.assert_close(m.predict_members(obs, act), ref_mean, atol=1e-5, rtol=1e-5)
        torch.testing.assert_close(
            m.predict_members(obs, act, sample=True, generator=torch.Generator().manual_seed(0)),
            ref_sample, atol=1e-5, rtol=1e-5)
        with torch.no_grad():
            torch.testing.assert_close(m.ensemble(x_in)[0], ref_fwd, atol=1e-5, rtol=1e-5)
    finally:
        torch.set_num_threads(threads)


def test_members_are_initialized_independently():
    net = EnsembleMLP(3, 5, 2, (8,))
    w = net.layers[0].weight
    assert not torch.allclose(w[0], w[1]) and not torch.allclose(w[1], w[2])


def test_gaussian_logvar_within_bounds_for_extreme_inputs():
    lo, hi = torch.tensor([-10.0]), torch.tensor([0.5])
    raw = torch.tensor([-1e30, -1e6, -50.0, -10.0, 0.0, 0.5, 10.0, 1e6, 1e30])
    lv = bound_logvar(raw, lo, hi)
    assert torch.isfinite(lv).all()
    assert float(lv.min()) >= -10.0 and float(lv.max()) <= 0.5 + 1e-4
    assert torch.all(lv[1:] >= lv[:-1])          # monotone in raw
    net = EnsembleMLP(2, 3, 2, (8,), gaussian=True)
    with torch.no_grad():
        _, logvar = net(1e4 * torch.randn(2, 100, 3))
    assert torch.isfinite(logvar).all()
    assert float(logvar.min()) >= -10.0 - 1e-4 and float(logvar.max()) <= 0.5 + 1e-4
    # the bounds are learned parameters with the PETS penalty sum(max) - sum(min)
    assert isinstance(net.max_logvar, nn.Parameter)
    assert net.logvar_bound_penalty().item() == pytest.approx(2 * 0.5 - 2 * -10.0)
    fixed = EnsembleMLP(2, 3, 2, (8,), gaussian=True, learn_logvar_bounds=False)
    assert "max_logvar" in dict(fixed.named_buffers()) and float(fixed.logvar_bound_penalty()) == 0.0


def test_ensemble_bad_arguments():
    with pytest.raises(ValueError, match="ensemble_size"):
        EnsembleMLP(0, 3, 2, (8,))
    with pytest.raises(ValueError, match="activation.*elu.*relu"):
        EnsembleMLP(2, 3, 2, (8,), activation="sigmoidish")
    with pytest.raises(ValueError, match="hidden_sizes"):
        EnsembleMLP(2, 3, 2, (8, 0))
    with pytest.raises(ValueError, match="min_logvar"):
        EnsembleMLP(2, 3, 2, (8,), gaussian=True, min_logvar=1.0, max_logvar=0.0)
    net = EnsembleMLP(2, 3, 2, (8,))
    with pytest.raises(ValueError, match=r"\(2, N, 3\)"):
        net(torch.zeros(3, 5, 3))
    with pytest.raises(ValueError, match=r"\(N, 3\)"):
        net.forward_shared(torch.zeros(5, 4))


# ---------------------------------------------------------------------------- prediction
@pytest.mark.parametrize("batch", [(), (5,), (2, 3)])
def test_prediction_shapes_for_any_batch_shape(batch):
    m = fitted_model()
    obs, act = torch.randn(*batch, OBS), torch.randn(*batch, ACT)
    assert m.predict(obs, act).shape == (3, *batch, OBS)
    assert m.predict(obs, act, reduce="mean").shape == (*batch, OBS)
    pm = m.predict_members(torch.randn(3, *batch, OBS), torch.randn(3, *batch, ACT))
    assert pm.shape == (3, *batch, OBS) and pm.dtype == torch.float32
    # predict = every member on the same input = predict_members on E copies
    same = m.predict_members(obs.expand(3, *batch, OBS), act.expand(3, *batch, ACT))
    torch.testing.assert_close(same, m.predict(obs, act))
    assert m.predict_members(torch.randn(3, 0, OBS), torch.randn(3, 0, ACT)).shape == (3, 0, OBS)


def test_predictions_do_not_alias_reused_scratch_buffers():
    m = fitted_model()
    obs, act = torch.randn(3, 50, OBS), torch.randn(3, 50, ACT)
    first = m.predict_members(obs, act)
    keep = first.clone()
    small = m.predict_members(obs[:, :7], act[:, :7])          # smaller: reuses the buffers
    torch.testing.assert_close(small, keep[:, :7], atol=1e-6, rtol=1e-6)
    again = m.predict_members(obs + 1.0, act)
    assert torch.equal(first, keep)                             # earlier result untouched
    assert not torch.equal(again, first)
    m.clear_inference_cache()
    torch.testing.assert_close(m.predict_members(obs, act), keep)
    # scratch buffers made under inference_mode still work outside it, and the other way
    m.clear_inference_cache()
    with torch.inference_mode():
        inside = m.predict_members(obs, act)
    torch.testing.assert_close(m.predict_members(obs, act), inside)
    m.set_inference_dtype(torch.bfloat16)
    with torch.inference_mode():
        m.predict_members(obs, act)
    m.predict_members(obs, act)


def test_prediction_is_delta_with_normalization_formula():
    m = fitted_model(gaussian=True)
    nz = m.normalizer
    obs, act = torch.randn(3, 6, OBS), torch.randn(3, 6, ACT)
    x = torch.cat([nz.normalize_obs(obs), nz.normalize_act(act)], -1)
    with torch.no_grad():
        f, _ = m.ensemble(x)
    expected = obs + nz.delta_mean + (nz.delta_std + nz.eps) * f   # s + Unnormalize(f), eq. (6)
    torch.testing.assert_close(m.predict_members(obs, act), expected, atol=1e-5, rtol=1e-5)
    # member e really runs on obs[e]
    single = m.predict(obs[1], act[1])[1]
    torch.testing.assert_close(m.predict_members(obs, act)[1], single, atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("gaussian", [False, True])
@pytest.mark.parametrize("activation", ["relu", "tanh", "silu", "elu"])
@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_inference_path_equals_network_forward_with_nonzero_biases(activation, dtype, gaussian):
    # predict_members runs on cached, padded weights with the biases folded into an extra
    # constant input channel; this checks that rewrite against the plain network forward.
    torch.manual_seed(3)
    m = fitted_model(activation=activation, hidden_sizes=(20, 13), gaussian=gaussian)
    with torch.no_grad():
        for layer in m.ensemble.layers:
            layer.bias.normal_(0.0, 0.5)
    nz = m.normalizer
    obs, act = torch.randn(3, 40, OBS), torch.randn(3, 40, ACT)
    x = torch.cat([nz.normalize_obs(obs), nz.normalize_act(act)], -1)
    with torch.no_grad():
        f = m.ensemble(x)
    f = f[0] if gaussian else f          # the mean head
    expected = obs + nz.delta_mean + (nz.delta_std + nz.eps) * f
    m.set_inference_dtype(dtype)
    tol = 1e-5 if dtype == torch.float32 else 5e-2
    torch.testing.assert_close(m.predict_members(obs, act), expected, atol=tol, rtol=tol)


@pytest.mark.parametrize("gaussian", [False, True])
@pytest.mark.parametrize("dtype", [torch.float32, torch.bfloat16])
def test_component_constant_in_data_never_drifts(dtype, gaussian):
    # A state component that never changed in the data (a goal coordinate) is predicted as
    # exactly itself plus its constant change, by every member, sampled or not.
    d = linear_system(500)
    d["next_obs"][:, 1] = d["obs"][:, 1] + 0.25                # constant change of component 1
    m = fitted_model(d, gaussian=gaussian)
    assert m.normalizer.delta_varies.tolist() == [i != 1 for i in range(OBS)]
    with torch.no_grad():
        for layer in m.ensemble.layers:
            layer.bias.normal_(0.0, 0.5)                   # the network output for it is nonzero
    m.set_inference_dtype(dtype)
    obs, act = torch.randn(3, 40, OBS), torch.randn(3, 40, ACT)
    for sample in (False, True):
        if sample and not gaussian:
            continue
        nxt = m.predict_members(obs, act, sample=sample, generator=torch.Generator().manual_seed(0))
        torch.testing.assert_close(nxt[..., 1], obs[..., 1] + 0.25, rtol=0, atol=1e-6)
        assert (nxt[..., 0] - obs[..., 0]).std() > 1e-3         # the others still move
    # a state dict from before the mask existed loads, as "every component varies"
    state = {k: v for k, v in m.normalizer.state_dict().items() if k != "delta_varies"}
    fresh = Normalizer(OBS, ACT)
    fresh.load_state_dict(state)
    assert bool(fresh.delta_varies.all())


def test_gaussian_sampling_is_seeded_and_spread_matches_variance():
    m = fitted_model(gaussian=True)
    obs, act = torch.randn(3, 4000, OBS), torch.randn(3, 4000, ACT)
    s1 = m.predict_members(obs, act, sample=True, generator=torch.Generator().manual_seed(3))
    s2 = m.predict_members(obs, act, sample=True, generator=torch.Generator().manual_seed(3))
    torch.testing.assert_close(s1, s2, rtol=0, atol=0)
    mean = m.predict_members(obs, act)
    nz = m.normalizer
    x = torch.cat([nz.normalize_obs(obs), nz.normalize_act(act)], -1)
    with torch.no_grad():
        _, logvar = m.ensemble(x)
    std = (0.5 * logvar).exp() * (nz.delta_std + nz.eps)
    z = (s1 - mean) / std                    # should be standard normal
    assert abs(float(z.mean())) < 0.05 and abs(float(z.std()) - 1.0) < 0.05


def test_predict_bad_arguments():
    m = fitted_model()
    with pytest.raises(ValueError, match="obs"):
        m.predict(torch.zeros(5, OBS + 1), torch.zeros(5, ACT))
    with pytest.raises(ValueError, match="batch shape"):
        m.predict(torch.zeros(5, OBS), torch.zeros(4, ACT))
    with pytest.raises(ValueError, match="reduce"):
        m.predict(torch.zeros(OBS), torch.zeros(ACT), reduce="median")
    with pytest.raises(ValueError, match=r"obs must have shape \(3, \*B, 4\)"):
        m.predict_members(torch.zeros(2, 5, OBS), torch.zeros(2, 5, ACT))
    with pytest.raises(ValueError, match="act must have shape"):
        m.predict_members(torch.zeros(3, 5, OBS), torch.zeros(3, 6, ACT))
    with pytest.raises(TypeError, match="torch tensors"):
        m.predict_members(np.zeros((3, 5, OBS)), np.zeros((3, 5, ACT)))


def test_model_bad_arguments():
    with pytest.raises(ValueError, match="ensemble_size"):
        small_model(ensemble_size=0)
    with pytest.raises(ValueError, match="activation"):
        small_model(activation="gelu2")
    with pytest.raises(ValueError, match="learning_rate"):
        small_model(learning_rate=0.0)
    with pytest.raises(ValueError, match="dtype"):
        small_model().set_inference_dtype(torch.float16)
    m = fitted_model()
    d = linear_system(50)
    with pytest.raises(ValueError, match="batch_size"):
        m.train_steps(d, 1, 0)
    with pytest.raises(ValueError, match="val_fraction"):
        m.train_steps(d, 1, 8, val_fraction=1.0)
    with pytest.raises(ValueError, match="patience needs a validation split"):
        m.train_steps(d, 1, 8, patience=2)
    with pytest.raises(ValueError, match="missing the key"):
        m.train_steps({"obs": d["obs"], "act": d["act"]}, 1, 8)
    with pytest.raises(ValueError, match=r"data\['act'\] must have shape"):
        m.train_steps({**d, "act": d["act"][:, :1]}, 1, 8)
    with pytest.raises(TypeError, match="replay buffer"):
        m.train_steps([1, 2, 3], 1, 8)


def test_bf16_inference_close_to_fp32_and_refreshes_after_training():
    d = linear_system(500)
    m = fitted_model(d, hidden_sizes=(64, 64))
    m.train_steps(d, 30, 64, generator=0)
    obs = torch.as_tensor(d["obs"][:200]).expand(3, 200, OBS)
    act = torch.as_tensor(d["act"][:200]).expand(3, 200, ACT)
    ref = m.predict_members(obs, act)
    m.set_inference_dtype(torch.bfloat16)
    low = m.predict_members(obs, act)
    assert low.dtype == torch.float32
    # relative to the size of the predicted change (bf16 has ~3 significant digits)
    delta = (ref - obs).abs().mean()
    assert float((low - ref).abs().mean()) < 0.02 * float(delta)
    assert float((low - ref).abs().max()) < 0.1 * float(delta) + 1e-3
    # the state addition is fp32: shift the data by 1000 (same normalized inputs, same
    # deltas); bf16 would round such states to steps of 4-8, fp32 keeps the small change
    far = {k: v + (1000.0 if k != "act" else 0.0) for k, v in d.items()}
    m_far = fitted_model(far, hidden_sizes=(64, 64))
    m_far.ensemble.load_state_dict(m.ensemble.state_dict())
    m_far.set_inference_dtype(torch.bfloat16)
    change = m_far.predict_members(obs + 1000.0, act) - (obs + 1000.0)
    assert float((change - (ref - obs)).abs().mean()) < 0.05 * float(delta)
    # after a training step the bf16 weight copies are refreshed
    m.train_steps(d, 5, 64, generator=1)
    low2 = m.predict_members(obs, act)
    m.set_inference_dtype(torch.float32)
    ref2 = m.predict_members(obs, act)
    assert not torch.equal(ref2, ref)
    assert float((low2 - ref2).abs().mean()) < 0.02 * float(delta)


# ---------------------------------------------------------------------------- training
def test_fits_linear_system_to_near_zero_loss():
    d = linear_system(2000)
    m = fitted_model(d, hidden_sizes=(64, 64), learning_rate=3e-3)
    res = m.train_steps(FakeBuffer(d), 600, 128, generator=0)
    assert isinstance(res, TrainResult) and len(res) == 600 and res.num_steps == 600
    assert res.losses[0] > 0.3
    assert np.mean(res.losses[-20:]) < 0.01
    # one-step predictions in raw units are accurate on held-out data
    test = linear_system(300, seed=5)
    pred = m.predict(test["obs"], test["act"], reduce="mean").numpy()
    rel = np.abs(pred - test["next_obs"]).mean() / np.abs(test["next_obs"] - test["obs"]).mean()
    assert rel < 0.1
    assert max(m.evaluate(test)) < 0.02


def test_gaussian_head_trains_and_learns_bounds():
    d = linear_system(1000)
    rng = np.random.default_rng(1)
    d["next_obs"] = d["next_obs"] + 0.05 * rng.normal(size=d["next_obs"].shape).astype(np.float32)
    m = fitted_model(d, gaussian=True, hidden_sizes=(32, 32), learning_rate=3e-3)
    hi0 = m.ensemble.max_logvar.detach().clone()
    res = m.train_steps(d, 300, 128, generator=0)
    assert np.mean(res.losses[-20:]) < np.mean(res.losses[:20]) - 1.0   # NLL falls
    assert not torch.equal(hi0, m.ensemble.max_logvar.detach())           # bounds are trained


def test_members_see_different_batches(monkeypatch):
    d = linear_system(300)
    m = fitted_model(d)
    seen: list[torch.Tensor] = []
    orig = m._draw_batch_indices

    def spy(n, batch_size, gen):
        idx = orig(n, batch_size, gen)
        seen.append(idx.clone())
        return idx

    monkeypatch.setattr(m, "_draw_batch_indices", spy)
    m.train_steps(d, 3, 32, generator=0)
    assert len(seen) == 3 and seen[0].shape == (3, 32)
    for idx in seen:
        assert not torch.equal(idx[0], idx[1]) and not torch.equal(idx[1], idx[2])
    assert not torch.equal(seen[0], seen[1])     # fresh indices at every step
    # behaviour: two members with identical weights diverge after one step (different data)
    with torch.no_grad():
        for layer in m.ensemble.layers:
            layer.weight[1].copy_(layer.weight[0])
            layer.bias[1].copy_(layer.bias[0])
    m.train_steps(d, 1, 32, generator=1)
    w = m.ensemble.layers[0].weight
    assert not torch.allclose(w[0], w[1])


def test_bootstrap_resamples_per_member():
    d = linear_system(400)
    m = fitted_model(d)
    res = m.train_steps(d, 20, 32, generator=0, bootstrap=True)
    assert len(res.losses) == 20 and np.isfinite(res.losses).all()


def test_warm_start_optimizer_state_continues():
    d = linear_system(200)
    m = fitted_model(d)
    opt = m.optimizer
    m.train_steps(d, 5, 16, generator=0)
    p = m.ensemble.layers[0].weight
    assert int(m.optimizer.state[p]["step"]) == 5
    m.train_steps(d, 7, 16, generator=1)
    assert m.optimizer is opt and int(m.optimizer.state[p]["step"]) == 12


def test_train_before_update_normalizer_raises():
    m = small_model()
    with pytest.raises(RuntimeError, match="update_normalizer"):
        m.train_steps(linear_system(50), 1, 8)


def test_early_stopping_restores_best_weights():
    # 60 noisy rows and a wide net: validation loss first falls, then rises (overfitting)
    rng = np.random.default_rng(0)
    d = linear_system(60)
    d["next_obs"] = d["next_obs"] + 0.5 * rng.normal(size=d["next_obs"].shape).astype(np.float32)
    m = fitted_model(d, hidden_sizes=(128, 128), learning_rate=3e-3)
    res = m.train_steps(d, 2000, 32, generator=0, val_fraction=0.25, patience=5, eval_every=10)
    assert res.stopped_early and res.num_steps < 2000 and len(res.losses) == res.num_steps
    assert res.val_size == 15 and res.train_size == 45
    assert res.best_val_loss == min(res.val_losses) < res.val_losses[-1]
    assert res.best_step > 0 and res.best_val_loss < res.val_losses[0]   # a trained best
    assert len(res.val_losses) - 1 - res.val_losses.index(res.best_val_loss) == 5
    val = {k: v[res.val_indices] for k, v in d.items()}
    assert np.mean(m.evaluate(val)) == pytest.approx(res.best_val_loss, rel=1e-5, abs=1e-7)


def test_checkpoint_round_trip_gives_identical_next_losses():
    d = linear_system(300)
    a = fitted_model(d)
    a.train_steps(d, 10, 32, generator=0)
    ckpt = a.checkpoint()
    b = DynamicsModel.from_checkpoint(ckpt)
    c = small_model(seed=123)                        # different init, then loaded
    c.load_state_dict(a.state_dict())
    c.load_optimizer_state_dict(a.optimizer_state_dict())
    la = a.train_steps(d, 10, 32, generator=7).losses
    lb = b.train_steps(d, 10, 32, generator=7).losses
    lc = c.train_steps(d, 10, 32, generator=7).losses
    assert la == lb == lc


def test_same_seed_same_loss_history():
    d = linear_system(300)
    runs = []
    for _ in range(2):
        m = fitted_model(d, seed=42)
        runs.append(m.train_steps(d, 15, 32, generator=np.random.default_rng(9),
                                  val_fraction=0.2, eval_every=5))
    assert runs[0].losses == runs[1].losses and runs[0].val_losses == runs[1].val_losses
    other = fitted_model(d, seed=43).train_steps(d, 15, 32, generator=np.random.default_rng(9))
    assert other.losses != runs[0].losses


def test_zero_steps_and_progress_bar():
    d = linear_system(100)
    m = fitted_model(d)
    assert m.train_steps(d, 0, 8).losses == []
    assert len(m.train_steps(d, 3, 8, progress=True)) == 3


# ---------------------------------------------------------------------------- open loop
def test_open_loop_error_grows_with_horizon_and_shapes():
    d = linear_system(1500)
    m = fitted_model(d, hidden_sizes=(32, 32))
    m.train_steps(d, 150, 64, generator=0)
    rng = np.random.default_rng(3)
    a_mat, b_mat = linear_matrices()
    acts = rng.uniform(-1, 1, size=(20, ACT)).astype(np.float32)
    states = [rng.normal(size=OBS)]
    for t in range(20):
        states.append(a_mat @ states[-1] + acts[t] @ b_mat)
    obs_seq = np.asarray(states, dtype=np.float32)
    r = open_loop_error(m, obs_seq, acts, horizon=15)
    assert r["member_error"].shape == (3, 15) and r["error_mean"].shape == (15,)
    assert r["predictions"].shape == (3, 16, OBS) and r["targets"].shape == (16, OBS)
    np.testing.assert_allclose(r["predictions"][:, 0], np.broadcast_to(obs_seq[0], (3, OBS)))
    assert np.all(np.isfinite(r["spread"])) and np.all(r["error_std"] >= 0)
    assert r["error_mean"][-3:].mean() > r["error_mean"][:3].mean()
    assert r["spread"][-3:].mean() > r["spread"][:3].mean()
    # step 1 equals the one-step prediction
    one = m.predict(obs_seq[0], acts[0]).numpy()
    np.testing.assert_allclose(r["predictions"][:, 1], one, atol=1e-5)
    batched = open_loop_error(m, np.stack([obs_seq, obs_seq]), np.stack([acts, acts]), horizon=15)
    np.testing.assert_allclose(batched["error_mean"], r["error_mean"], rtol=1e-5)
    with pytest.raises(ValueError, match="horizon"):
        open_loop_error(m, obs_seq, acts, horizon=21)
    with pytest.raises(ValueError, match="act_seq"):
        open_loop_error(m, obs_seq, acts[:-1])


@pytest.mark.gpu
def test_cuda_predictions_match_cpu():
    d = linear_system(300)
    m = fitted_model(d)
    m.train_steps(d, 5, 32, generator=0)
    obs, act = torch.randn(3, 7, OBS), torch.randn(3, 7, ACT)
    ref = m.predict_members(obs, act)
    g = DynamicsModel.from_checkpoint(m.checkpoint(), device="cuda")
    assert g.device.type == "cuda" and g.normalizer.obs_std.device.type == "cuda"
    out = g.predict_members(obs.cuda(), act.cuda())
    torch.testing.assert_close(out.cpu(), ref, atol=1e-4, rtol=1e-4)
    g.train_steps(d, 3, 32, generator=0)       # data moved to the device once per call
    g.set_inference_dtype(torch.bfloat16)
    assert g.predict_members(obs.cuda(), act.cuda()).dtype == torch.float32
