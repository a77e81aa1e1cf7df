"""The fast inference path (FusedInference) against the plain formula (reference_next_states).

Every trick of the fast path (folded biases, padding, reused buffers, row chunks, row blocks
for the thread load, the bf16 int16 ReLU) is exercised here and must give the reference's
numbers: within 1e-5 in float32, within 5e-2 with bfloat16 weights. Both CPU kernel choices
(``bmm``, and oneDNN's packed linear where torch has oneDNN) are held to the same tolerances,
whichever of them this machine's default is.
"""

from __future__ import annotations

import numpy as np
import pytest
import torch

from mbrl_lib.models import DynamicsModel
from mbrl_lib.models.inference import INFERENCE_DTYPES, FusedInference, reference_next_states

OBS, ACT, E = 5, 3, 3
TOL = {torch.float32: 1e-5, torch.bfloat16: 5e-2}
CLOSE_DTYPES = (torch.float32, torch.bfloat16)      # int8 is checked on its own, below
BACKENDS = ["bmm", *(["onednn"] if torch.backends.mkldnn.is_available() else [])]


def engine(m: DynamicsModel, dtype: torch.dtype = torch.float32, backend: str = "bmm") -> FusedInference:
    fused = FusedInference(m.ensemble, m.normalizer)
    fused.set_dtype(dtype)
    fused.backend = backend
    return fused


def model(gaussian: bool = False, activation: str = "relu", hidden=(20, 13), seed: int = 0,
          constant_component: bool = False) -> DynamicsModel:
    """A model with fitted statistics and non-zero biases (so the folded bias matters)."""
    rng = np.random.default_rng(seed)
    obs = rng.normal(size=(400, OBS)) * np.array([1.0, 2.0, 0.5, 3.0, 1.5])
    act = rng.uniform(-1, 1, size=(400, ACT))
    nxt = obs + 0.1 * rng.normal(size=obs.shape)
    if constant_component:
        nxt[:, 1] = obs[:, 1] + 0.25                   # a goal coordinate: constant change
    m = DynamicsModel(OBS, ACT, E, hidden, activation=activation, gaussian=gaussian, seed=seed)
    m.update_normalizer(obs, act, nxt)
    with torch.no_grad():
        for layer in m.ensemble.layers:
            layer.bias.normal_(0.0, 0.5, generator=torch.Generator().manual_seed(seed))
    return m


def inputs(n: int, seed: int = 1) -> tuple[torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    return 2 * torch.randn(E, n, OBS, generator=g), torch.rand(E, n, ACT, generator=g) * 2 - 1


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("dtype", CLOSE_DTYPES)
@pytest.mark.parametrize("activation", ["relu", "tanh", "silu", "elu"])
@pytest.mark.parametrize("gaussian", [False, True])
def test_fused_equals_reference(dtype, activation, gaussian, backend):
    m = model(gaussian, activation)
    obs, act = inputs(40)
    noise = torch.randn(E, 40, OBS, generator=torch.Generator().manual_seed(2)) if gaussian else None
    ref = reference_next_states(m.ensemble, m.normalizer, obs, act, noise)
    fused = engine(m, dtype, backend)
    out = fused(obs, act, noise)
    assert fused.kernels() == (backend if dtype == torch.float32 else "bmm")   # oneDNN's are float32 only
    assert out.dtype == torch.float32 and out.shape == (E, 40, OBS)
    torch.testing.assert_close(out, ref, atol=TOL[dtype], rtol=TOL[dtype])


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("dtype", CLOSE_DTYPES)
def test_row_chunks_and_thread_blocks_give_the_reference(dtype, backend):
    m = model(gaussian=True)
    obs, act = inputs(96)
    noise = torch.randn(E, 96, OBS, generator=torch.Generator().manual_seed(3))
    ref = reference_next_states(m.ensemble, m.normalizer, obs, act, noise)
    fused = engine(m, dtype, backend)
    threads = torch.get_num_threads()
    try:
        for n_threads in (1, 2):              # 2 threads: 3 members cut into 2 row blocks each
            torch.set_num_threads(n_threads)
            for rows in (None, 0, 16, 50):    # 50: unequal cut of 96 rows into equal chunks
                fused.chunk_rows = rows
                assert fused.rows_per_pass(E, 96, obs.device) == (96 if rows in (None, 0) else rows if 96 % rows == 0 else 48)
                torch.testing.assert_close(fused(obs, act, noise), ref, atol=TOL[dtype], rtol=TOL[dtype])
    finally:
        torch.set_num_threads(threads)


@pytest.mark.parametrize("backend", BACKENDS)
def test_reused_buffers_never_leak_into_results(backend):
    m = model()
    fused = engine(m, backend=backend)
    big, small = inputs(64), inputs(7, seed=5)
    first = fused(*big)
    keep = first.clone()
    out_small = fused(*small)                                  # a smaller call reuses the buffers
    torch.testing.assert_close(out_small, reference_next_states(m.ensemble, m.normalizer, *small),
                               atol=1e-5, rtol=1e-5)
    assert torch.equal(first, keep)                            # an earlier result is not a view of a buffer
    fused.clear()
    assert torch.equal(fused(*big), keep)                      # rebuilt weights: the same numbers


@pytest.mark.parametrize("backend", BACKENDS)
def test_prepared_weights_follow_training_and_normalizer_changes(backend):
    m = model()
    m.inference_backend = backend
    obs, act = inputs(30)
    before = m.predict_members(obs, act)
    d = {"obs": np.random.default_rng(0).normal(size=(200, OBS)),
         "act": np.random.default_rng(1).uniform(-1, 1, size=(200, ACT))}
    d["next_obs"] = d["obs"] + 1.0
    m.train_steps(d, 3, 32, generator=0)                       # parameters change
    after_training = m.predict_members(obs, act)
    assert not torch.equal(before, after_training)
    torch.testing.assert_close(after_training, reference_next_states(m.ensemble, m.normalizer, obs, act),
                               atol=1e-5, rtol=1e-5)
    m.update_normalizer(d["obs"], d["act"], d["next_obs"])     # statistics change
    torch.testing.assert_close(m.predict_members(obs, act),
                               reference_next_states(m.ensemble, m.normalizer, obs, act), atol=1e-5, rtol=1e-5)
    with torch.no_grad():
        m.ensemble.layers[0].weight.data.mul_(0.5)            # through .data: torch does not count it
    m.invalidate_inference_cache()
    torch.testing.assert_close(m.predict_members(obs, act),
                               reference_next_states(m.ensemble, m.normalizer, obs, act), atol=1e-5, rtol=1e-5)


@pytest.mark.parametrize("backend", BACKENDS)
@pytest.mark.parametrize("dtype", INFERENCE_DTYPES)
def test_constant_component_is_exact_in_both_paths(dtype, backend):
    m = model(gaussian=True, constant_component=True)
    obs, act = inputs(40)
    noise = torch.randn(E, 40, OBS, generator=torch.Generator().manual_seed(4))
    for path in ("reference", "fused"):
        if path == "reference":
            out = reference_next_states(m.ensemble, m.normalizer, obs, act, noise)
        else:
            out = engine(m, dtype, backend)(obs, act, noise)
        torch.testing.assert_close(out[..., 1], obs[..., 1] + 0.25, rtol=0, atol=1e-6)


@pytest.mark.parametrize("backend", BACKENDS)
def test_fp32_fast_path_is_deterministic_and_model_uses_it(backend):
    m = model(gaussian=True)
    m.inference_backend = backend
    obs, act = inputs(500)
    g = lambda: torch.Generator().manual_seed(9)  # noqa: E731
    a = m.predict_members(obs, act, sample=True, generator=g())
    b = m.predict_members(obs, act, sample=True, generator=g())
    assert torch.equal(a, b)
    noise = torch.randn(obs.shape, generator=g())              # what predict_members draws
    assert torch.equal(engine(m, backend=backend)(obs, act, noise), a)


def test_bad_arguments_name_the_problem():
    m = model()
    with pytest.raises(ValueError, match="dtype must be one of"):
        FusedInference(m.ensemble, m.normalizer).set_dtype(torch.float16)
    with pytest.raises(ValueError, match="noise needs a Gaussian head"):
        reference_next_states(m.ensemble, m.normalizer, *inputs(4), noise=torch.zeros(E, 4, OBS))
    with pytest.raises(ValueError, match="inference_chunk_rows"):
        m.inference_chunk_rows = -1
    with pytest.raises(ValueError, match="inference_backend must be 'bmm', 'onednn' or 'reference'"):
        m.inference_backend = "mkl"


def test_an_unpickled_engine_takes_the_kernels_of_its_machine(monkeypatch):
    import pickle

    import mbrl_lib.hardware as hw

    m = model()
    fused = engine(m, backend="onednn")
    monkeypatch.setenv(hw.CPU_GEMM_ENV, "bmm")                 # "another machine"
    copy = pickle.loads(pickle.dumps(fused))
    assert copy.backend == "bmm"
    torch.testing.assert_close(copy(*inputs(20)), reference_next_states(m.ensemble, m.normalizer, *inputs(20)),
                               atol=1e-5, rtol=1e-5)


def test_the_cpu_gemm_rule_and_its_override(monkeypatch):
    # oneDNN on AMD CPUs (where MKL runs its AVX2 code by vendor), bmm everywhere else
    import mbrl_lib.hardware as hw

    def cpu(vendor: str, flags: str) -> None:
        monkeypatch.setattr(hw, "_cpuinfo", lambda: f"vendor_id\t: {vendor}\nflags\t\t: fpu {flags}\n")

    monkeypatch.delenv(hw.CPU_GEMM_ENV, raising=False)
    onednn = "onednn" if torch.backends.mkldnn.is_available() else "bmm"
    cpu("AuthenticAMD", "avx2 avx512f avx512_bf16")
    assert hw.cpu_vendor() == "AuthenticAMD" and hw.cpu_gemm_backend() == onednn
    cpu("AuthenticAMD", "avx2")
    assert hw.cpu_gemm_backend() == onednn
    cpu("AuthenticAMD", "avx")
    assert hw.cpu_gemm_backend() == "bmm"
    cpu("GenuineIntel", "avx2 avx512f amx_bf16")
    assert hw.cpu_gemm_backend() == "bmm"
    monkeypatch.setenv(hw.CPU_GEMM_ENV, "onednn")
    assert hw.cpu_gemm_backend() == "onednn"
    monkeypatch.setenv(hw.CPU_GEMM_ENV, "mkl")
    with pytest.raises(ValueError, match="MBRL_CPU_GEMM must be 'bmm' or 'onednn', got 'mkl'"):
        FusedInference(model().ensemble, model().normalizer)     # when the model is built, before any work


@pytest.mark.parametrize("activation", ["relu", "tanh"])
@pytest.mark.parametrize("gaussian", [False, True])
def test_int8_path_is_close_to_the_reference(activation, gaussian):
    # int8 is an approximation: its error is measured against the size of the predicted change
    m = model(gaussian, activation, hidden=(64, 64))
    obs, act = inputs(300)
    noise = torch.randn(E, 300, OBS, generator=torch.Generator().manual_seed(6)) if gaussian else None
    ref = reference_next_states(m.ensemble, m.normalizer, obs, act, noise)
    fused = FusedInference(m.ensemble, m.normalizer)
    fused.set_dtype(torch.qint8)
    out = fused(obs, act, noise)
    change = (ref - obs).norm()
    assert float((out - ref).norm()) < 0.05 * float(change)
    assert torch.equal(fused(obs, act, noise), out)          # the same call: the same numbers
    fused.chunk_rows = 64            # activation ranges are per call: chunks differ a little
    assert float((fused(obs, act, noise) - out).norm()) < 0.05 * float(change)
    # the model's own path, and a deep copy (packed int8 weights are rebuilt, not copied)
    import copy
    fused.chunk_rows = None
    m.set_inference_dtype(torch.qint8)
    assert torch.equal(m.predict_members(obs, act), fused(obs, act))
    twin = copy.deepcopy(m)
    assert torch.equal(twin.predict_members(obs, act), m.predict_members(obs, act))


def test_keep_freed_memory_applies_on_glibc_and_is_idempotent():
    import platform

    from mbrl_lib.hardware import keep_freed_memory, keeps_freed_memory

    on_glibc = platform.system() == "Linux" and platform.libc_ver()[0] == "glibc"
    assert keep_freed_memory() is on_glibc and keep_freed_memory() is on_glibc
    assert keeps_freed_memory() is on_glibc
