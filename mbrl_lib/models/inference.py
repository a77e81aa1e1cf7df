"""Inference of the dynamics ensemble: the plain formula, and the fast path planning runs on.

Planning spends nearly all of its time here: one random-shooting decision on the cheetah is
1000 candidates x 15 steps through 3 members of a 27-250-250-21 network, 6.7 GFLOP. Two
implementations of the same function live in this module, and the tests hold them equal
(float32: within 1e-5; bfloat16 weights: within 5e-2, about two significant digits):

* :func:`reference_next_states` is the model of chapter 2 written as the equations read,

      s' = s + mu_D + sigma_D * f_e(z),   z = ((s - mu_s) / (sigma_s + eps), (a - mu_a) / (sigma_a + eps)),

  one ``x @ W + b`` and one activation per layer, new tensors everywhere. It is the
  definition; read it first.

* :class:`FusedInference` computes the same thing for every member in one batched matmul per
  layer, with these tricks (each kept because it measured faster on the 2-core CPUs this
  project runs on; ``benchmarks/bench_inference.py`` times every one against the variant
  without it, side by side, so a trick that stops paying can be seen and removed):

  - **bias folded into the weights**: the activations carry a constant extra channel and the
    weight row that reads it holds the bias, so ``x @ W_aug`` is ``x @ W + b`` in one plain
    ``bmm`` (a separate bias pass measured 15-25% of the fp32 forward at 3 x 1000 rows);
  - **output unnormalization folded into the last layer** (``W_out * sigma_D``,
    ``b_out * sigma_D + mu_D``), the bias kept as a float32 term so the state addition
    ``s + delta`` is float32 even with bfloat16 weights;
  - **widths padded to multiples of 16** (one AVX-512 register of float32), the shapes the
    CPU GEMM kernels handle best;
  - **reused scratch buffers** instead of fresh activations at every call (fresh multi-MB
    tensors cost page faults: up to +40% measured at E = 10);
  - **row chunks** of about 16 MB of activations per pass through all layers for large
    batches, so that their activations stay in cache (one 256x256 layer alone, one thread,
    AMD EPYC AVX2: 62 GFLOP/s at 10,000 rows per member against 90 at 1,000). Measured in the
    whole forward at 10,000 rows per member, 2 threads, quiet: x1.02 without them on the AVX2
    EPYC, x1.09 on the AVX-512 EPYC with the bmm kernels and x1.17 there with the oneDNN
    kernels below (x1.00 at 1,000 rows on both);
  - **rows cut into blocks for an even thread load** (:func:`~mbrl_lib.models.ensemble.split_factor`:
    3 members on 2 threads would leave one thread idle a third of the time);
  - **bfloat16 ReLU on the int16 view** of the same bits (negative bf16 numbers are exactly
    the negative int16s): about 4x faster on CPU than torch's bf16 ``relu_``;
  - **oneDNN kernels on AMD CPUs** (:func:`~mbrl_lib.hardware.cpu_gemm_backend`):
    per member ``torch.ops.mkldnn._linear_pointwise`` (x @ W^T + b, activation fused) on
    weights packed ahead by oneDNN, instead of the bmm path above. MKL, behind ``torch.bmm`` in
    float32, runs its AVX2 code on AMD processors; oneDNN uses their AVX-512 where they have it. On the 2-core
    AMD EPYC with AVX-512 and AVX512-BF16 (2026-12-24, quiet, 2 threads): 1.24 against 2.33
    ms at 3 x 1,000 rows (1.88x), 10.4 against 23.3 ms at 3 x 10,000 (2.25x), 66% and 81% of
    the machine's best fp32 GEMM rate, oneDNN's on packed weights (bmm: 35-36%); one MPC step
    2.0-2.6x the straightforward code's speed, against 1.1x through bmm. Packing the weights
    ahead pays 1.15-1.16x. float32
    only: bf16 bmm already runs on oneDNN, and per-member oneDNN calls tie it in bf16 (1.00x).
    On an AVX2-only EPYC (family 23 model 1, 2026-12-24, one thread) one MPC step was
    1.10-1.18x faster through oneDNN in three of the four planning cases and 1.04x slower in
    the fourth; elsewhere (Intel) the bmm path stays;
  - **freed memory kept in the process** where the oneDNN kernels run (glibc's malloc
    thresholds raised, :func:`~mbrl_lib.hardware.keep_freed_memory`): oneDNN returns fresh
    outputs, which glibc's defaults hand back to the system and page-fault in again at every
    call (a 3 x 10,000-row forward: 24 against 9.6 ms). With it, planning passes whole batches
    (:meth:`FusedInference.preferred_rows_per_call`): one MPC step for ten episodes 10-11%
    faster than in blocks of 2,048 rows (``benchmarks/bench_allocator.py``);
  - **int8 hidden layers** (``torch.qint8``, CPU only): int8 weights, activations quantized
    to int8 at every call (fbgemm's dynamic quantization). On the 2-core AVX2 AMD EPYC,
    quiet, 2 threads: 3.38 against 3.62 ms for the fp32 fused forward at 3 x 1,000 rows
    (1.07x), 31.4 against 41.8 ms at 3 x 10,000 (1.33x), with an error of about 2.4% of the
    network output (relative norm). An approximation, so opt-in.

The input normalization stays an explicit multiply-add: folding it into the first layer
would lose precision through cancellation.

Example:

    >>> import torch
    >>> from mbrl_lib.models import DynamicsModel
    >>> from mbrl_lib.models.inference import reference_next_states
    >>> m = DynamicsModel(obs_dim=3, act_dim=2, ensemble_size=2, hidden_sizes=(8,), seed=0)
    >>> obs, act = torch.randn(2, 5, 3), torch.randn(2, 5, 2)
    >>> torch.allclose(m.predict_members(obs, act), reference_next_states(m.ensemble, m.normalizer, obs, act), atol=1e-5)
    True
"""

from __future__ import annotations

import math
import warnings
from typing import Any

import torch
from torch import Tensor

from mbrl_lib.hardware import cpu_gemm_backend, keep_freed_memory
from mbrl_lib.models.ensemble import ACTIVATIONS, EnsembleMLP, bound_logvar, split_factor
from mbrl_lib.models.normalizer import Normalizer

INFERENCE_DTYPES = (torch.float32, torch.bfloat16, torch.qint8)
"""The matmul dtypes of :class:`FusedInference` (the state addition is always float32).
``torch.qint8``: int8 weights with dynamic int8 activations in the hidden layers, see
:meth:`FusedInference._block_int8`."""

ONEDNN_ACTIVATIONS = {"relu": "relu", "tanh": "tanh", "silu": "swish", "swish": "swish"}
"""The activations oneDNN fuses into its linear (others run in place after it)."""

ONEDNN_ROWS_PER_CALL = 16384
"""Rows per member a planner may hand the oneDNN kernels in one call where freed memory is
kept (:meth:`FusedInference.preferred_rows_per_call`): ten episodes of 1,000 candidates in one
call. Measured on the 2-core AVX-512 EPYC, quiet, 2 threads, one MPC step for ten episodes:
random shooting 156-158 ms whole against 174-177 ms in blocks of 2,048 rows, CEM 620-624
against 690-706; with glibc's default thresholds the whole batch was 1.9-2.1x slower instead."""


def _pad16(n: int) -> int:
    """n rounded up to a multiple of 16 (64 bytes of float32: one AVX-512 register)."""
    return -(-n // 16) * 16


def _onednn_pack(w: Tensor) -> Tensor:
    """An (out, in) weight in oneDNN's packed layout for ``_linear_pointwise``. The row hint
    is one episode's decision (1,000 rows per member): packed for it, the 3-member cheetah
    forward ran 1.15x (1,000 rows) and 1.18x (10,000) faster than on the plain weight (AVX-512
    EPYC, quiet, 2 threads)."""
    return torch.ops.mkldnn._reorder_linear_weight(w, 1000)


def _member_loop_start(c: dict[str, Any], obs: Tensor, act: Tensor,
                       out: Tensor | None) -> tuple[Tensor, Tensor]:
    """What the per-member paths (int8, oneDNN) start from: the normalized input (E, N,
    obs_dim + act_dim) and s + mu_D + sigma_D * b_out (E, N, obs_dim), in float32, the second
    written into ``out`` when given."""
    x = torch.cat([obs, act], dim=-1).mul_(c["in_scale"]).add_(c["in_shift"])   # (x - mu) / (sigma + eps)
    nxt = torch.add(obs, c["b_mean"], out=out) if out is not None else torch.add(obs, c["b_mean"])
    return x, nxt


def _add_noise(c: dict[str, Any], nxt: Tensor, noise: Tensor, raw_logvar: Tensor) -> None:
    """nxt += noise * std in place, for a Gaussian head: the raw log-variance bounded, the
    normalized-space std exp(logvar / 2) unnormalized by (sigma_D + eps)."""
    logvar = bound_logvar(raw_logvar, c["min_lv"], c["max_lv"])
    nxt.addcmul_(noise, logvar.mul_(0.5).exp_().mul_(c["scale_d"]))


@torch.no_grad()
def reference_next_states(ensemble: EnsembleMLP, normalizer: Normalizer, obs: Tensor, act: Tensor,
                          noise: Tensor | None = None) -> Tensor:
    """The next states the model predicts, computed the plain way, in float32.

    Args:
        ensemble: the E members.
        normalizer: statistics of the data (fitted).
        obs: (E, N, obs_dim) states; member e sees obs[e].
        act: (E, N, act_dim) actions.
        noise: (E, N, obs_dim) standard normal draws for a Gaussian head (sample s' from the
            predicted distribution), or None for the mean.

    Returns:
        (E, N, obs_dim) next states.
    """
    nz = normalizer
    z = torch.cat([nz.normalize_obs(obs), nz.normalize_act(act)], dim=-1)      # model input
    act_fn = ACTIVATIONS[ensemble.activation][0]
    h = z
    for i, layer in enumerate(ensemble.layers):
        h = h @ layer.weight + layer.bias                      # (E, N, in) @ (E, in, out) + (E, 1, out)
        if i < len(ensemble.layers) - 1:
            h = act_fn(h)
    d = obs.shape[-1]
    mean = h[..., :d]                                          # f_e(z), a normalized state change
    nxt = obs + nz.delta_mean + nz.delta_out_scale() * mean    # s + Unnormalize(f_e(z))
    if noise is not None:
        if not ensemble.gaussian:
            raise ValueError("noise needs a Gaussian head; a deterministic model predicts only a mean")
        logvar = bound_logvar(h[..., d:], ensemble.min_logvar, ensemble.max_logvar)
        # std exp(logvar / 2) in normalized space, scaled to a real state change
        nxt = nxt + noise * torch.exp(0.5 * logvar) * nz.delta_out_scale()
    return nxt


class FusedInference:
    """The fast path of :func:`reference_next_states` (see the module docstring for why).

    Holds the prepared weights, rebuilt only when a parameter or a normalizer statistic
    changed, and the scratch buffers. Because the buffers are shared, one instance must not
    predict from two threads at once.

    Args:
        ensemble, normalizer: the model's members and statistics (kept by reference, so
            training and ``.to()`` are seen).

    Attributes:
        dtype: matmul dtype, one of :data:`INFERENCE_DTYPES`.
        backend: the CPU kernels of float32, ``"bmm"`` or ``"onednn"``
            (:func:`~mbrl_lib.hardware.cpu_gemm_backend` picks it per CPU; bfloat16 and other
            devices always use ``bmm``, see :meth:`kernels`), or ``"reference"``: float32
            through :func:`reference_next_states` itself (the plain path, which
            :mod:`mbrl_lib.algorithms.planning_kernels` times beside the fused ones).
        chunk_rows: rows per member per pass through all layers on CPU; None = automatic
            (about 16 MB of activations of the widest layer), 0 = everything in one pass.
    """

    def __init__(self, ensemble: EnsembleMLP, normalizer: Normalizer):
        self.ensemble, self.normalizer = ensemble, normalizer
        self.dtype: torch.dtype = torch.float32
        self.chunk_rows: int | None = None
        self.backend: str = cpu_gemm_backend()          # raises on a bad MBRL_CPU_GEMM, at build time
        self._act_inplace = ACTIVATIONS[ensemble.activation][1]
        self._version = 0
        # (dtype, kernels) -> (state key, prepared weights): switching dtypes (MPCPolicy sets
        # its planning dtype for each decision) reuses what was prepared for each
        self._prepared: dict[tuple[torch.dtype, str], tuple[tuple, dict[str, Any]]] = {}
        self._buffers: dict[tuple, Tensor] = {}

    def set_dtype(self, dtype: torch.dtype) -> None:
        if dtype not in INFERENCE_DTYPES:
            raise ValueError(f"dtype must be one of {INFERENCE_DTYPES}, got {dtype!r}")
        self.dtype = dtype

    def invalidate(self) -> None:
        """Rebuild the prepared weights at the next call (for changes torch does not count)."""
        self._version += 1

    def clear(self) -> None:
        """Free the prepared weights and the scratch buffers (rebuilt on demand)."""
        self._prepared.clear()
        self._buffers.clear()

    def _state_key(self) -> tuple:
        # Tensor._version increases with every in-place change (optimizer.step, copy_ in
        # load_state_dict and Normalizer.fit); data_ptr changes when tensors are replaced;
        # _version is bumped by the trainer as a second guard (a fused optimizer step does
        # not bump Tensor._version).
        ts = [*self.ensemble.parameters(), *self.ensemble.buffers(), *self.normalizer.buffers()]
        return (self._version, *((t.data_ptr(), t._version) for t in ts))

    @torch.no_grad()
    def weights(self) -> dict[str, Any]:
        """The weights prepared for inference, rebuilt only when something changed.

        Hidden layers are stored "augmented", (E, K, M) in the matmul dtype with K and M padded
        to multiples of 16: the activations carry one extra constant channel, and the row of
        the weight that reads it holds the bias. The channel enters the first layer as 1; each
        hidden layer maps it to pre-activation 1, so after the activation f it is f(1) (non-zero
        for every supported activation), and the next layer's bias row is divided by f(1).
        Padding columns are zero.

        The output layer has the unnormalization folded in (W_out * sigma_D and
        b_out * sigma_D + mu_D), its bias kept as a separate float32 term.
        """
        key = self._state_key()
        kernels = self.kernels()
        cached = self._prepared.get((self.dtype, kernels))
        if cached is not None and cached[0] == key:
            return cached[1]
        if kernels == "int8":
            if self.ensemble.layers[0].weight.device.type != "cpu":
                raise ValueError("int8 inference (torch.qint8) runs on CPU only; use float32 or "
                                 "bfloat16 on this device")
            prepared = self._int8_weights()
        elif kernels == "onednn":
            prepared = self._onednn_weights()
        else:
            prepared = self._fused_weights()
        self._prepared[(self.dtype, kernels)] = (key, prepared)
        return prepared

    def kernels(self, dtype: torch.dtype | None = None) -> str:
        """What a call in ``dtype`` (default: the current one) multiplies with: ``int8``
        (fbgemm), ``onednn`` or ``bmm``."""
        dtype = self.dtype if dtype is None else dtype
        if dtype == torch.qint8:
            return "int8"
        if self.backend == "reference" and dtype == torch.float32:
            return "reference"
        on_cpu = self.ensemble.layers[0].weight.device.type == "cpu"
        # float32 only: bf16 bmm already runs on oneDNN, and per-member calls only tied it
        # there (1.00x, AVX-512 EPYC, quiet, 2 threads)
        return "onednn" if self.backend == "onednn" and on_cpu and dtype == torch.float32 else "bmm"

    def preferred_rows_per_call(self) -> int | None:
        """Most rows per member one call should get from a planner on CPU (None: no preference).

        Where the float32 oneDNN kernels run, the process is first made to keep freed memory
        (:func:`~mbrl_lib.hardware.keep_freed_memory`, glibc only): their fresh outputs then
        cost no page faults, and :data:`ONEDNN_ROWS_PER_CALL` rows in one call run faster than
        blocks (the row chunks above still bound each pass's activations). Done here, where
        the planner asks, rather than by the applications, so that a notebook and ``mbrl run``
        cut the same batches the same way (sampled predictions draw their noise per block)."""
        if self.kernels() == "onednn" and keep_freed_memory():
            return ONEDNN_ROWS_PER_CALL
        return None

    def _float_terms(self) -> dict[str, Any]:
        """What every dtype keeps in float32: the input normalization (x * scale + shift), the
        output layer's bias with the unnormalization folded in (b_out * sigma_D + mu_D, (E, 1,
        obs_dim)), sigma_D itself and, for a Gaussian head, the log-variance bias and bounds."""
        nz, out = self.normalizer, self.ensemble.layers[-1]
        d, out_b = nz.obs_dim, out.bias.detach()
        scale_d = nz.delta_out_scale()                    # (obs_dim,) sigma_D + eps, 0 if constant
        in_scale, in_shift = nz.input_scale_shift()
        terms: dict[str, Any] = dict(b_mean=(out_b[..., :d] * scale_d + nz.delta_mean).contiguous(),
                                     scale_d=scale_d, in_scale=in_scale, in_shift=in_shift)
        if self.ensemble.gaussian:
            terms["b_lv"] = out_b[..., d:].contiguous()
            terms["min_lv"] = self.ensemble.min_logvar.detach().clone()
            terms["max_lv"] = self.ensemble.max_logvar.detach().clone()
        return terms

    def _fused_weights(self) -> dict[str, Any]:
        """:meth:`weights` for float32 and bfloat16: augmented, padded matrices."""
        dt = self.dtype
        nz, layers = self.normalizer, self.ensemble.layers
        f_one = float(ACTIVATIONS[self.ensemble.activation][0](torch.tensor(1.0)))
        hidden = []
        channel = 1.0                                  # value of the bias channel entering
        for lay in layers[:-1]:
            w, b = lay.weight.detach(), lay.bias.detach()          # (E, k, h), (E, 1, h)
            e_, k, h = w.shape
            w_aug = torch.zeros(e_, _pad16(k + 1), _pad16(h + 1), dtype=torch.float32, device=w.device)
            w_aug[:, :k, :h] = w
            w_aug[:, k, :h] = b[:, 0] / channel      # the bias, read from the channel
            w_aug[:, k, h] = 1.0 / channel           # carries the channel on (pre-activation 1)
            hidden.append(w_aug.to(dt))
            channel = f_one
        out_w = layers[-1].weight.detach()
        d = nz.obs_dim
        k_out = _pad16(out_w.shape[1] + 1)                 # rows: last hidden width, augmented
        prepared = self._float_terms()
        w_mean = torch.zeros(out_w.shape[0], k_out, _pad16(d), dtype=dt, device=out_w.device)
        w_mean[:, :out_w.shape[1], :d] = out_w[..., :d] * prepared["scale_d"]
        prepared.update(hidden=hidden, w_mean=w_mean, split={})
        if self.ensemble.gaussian:
            w_lv = torch.zeros(out_w.shape[0], k_out, d, dtype=dt, device=out_w.device)
            w_lv[:, :out_w.shape[1]] = out_w[..., d:]
            prepared["w_lv"] = w_lv
        return prepared

    def _int8_weights(self) -> dict[str, Any]:
        """Per member: the hidden layers as packed int8 weights (one scale per output channel,
        symmetric) with float32 biases; the output layer in float32, unnormalization folded in."""
        nz, layers = self.normalizer, self.ensemble.layers
        packed = []
        for m in range(self.ensemble.ensemble_size):
            member = []
            for lay in layers[:-1]:
                w = lay.weight.detach()[m].t().contiguous().float().cpu()    # (out, in)
                scale = (w.abs().amax(dim=1).clamp_min(1e-12) / 127.0).double()
                with warnings.catch_warnings():
                    # PyTorch 2.15 deprecates creating quantized tensors (pytorch#184982);
                    # fbgemm's packed int8 linear still needs one, and torch._int_mm measured
                    # 1.8 GFLOP/s on CPU, no replacement. Revisit when the op is removed.
                    warnings.filterwarnings("ignore", message=".*quantized tensor creation", category=UserWarning)
                    qw = torch.quantize_per_channel(w, scale, torch.zeros(w.shape[0], dtype=torch.long), 0,
                                                    torch.qint8)
                member.append(torch.ops.quantized.linear_prepack(qw, lay.bias.detach()[m, 0].float().cpu()))
            packed.append(member)
        out_w = layers[-1].weight.detach()
        d = nz.obs_dim
        prepared = self._float_terms()
        prepared.update(packed=packed, w_mean=(out_w[..., :d] * prepared["scale_d"]).contiguous())
        if self.ensemble.gaussian:
            prepared["w_lv"] = out_w[..., d:].contiguous()
        return prepared

    def _onednn_weights(self) -> dict[str, Any]:
        """Per member (float32, the only dtype :meth:`kernels` sends to oneDNN): every layer's
        weight transposed to (out, in) and packed by oneDNN, with the hidden biases; the output
        layer without bias (its bias, unnormalization folded in, is added as in the other paths)."""
        nz, layers = self.normalizer, self.ensemble.layers
        d = nz.obs_dim

        def pack(w: Tensor) -> Tensor:
            return _onednn_pack(w.t().contiguous())

        prepared = self._float_terms()
        members = []
        for m in range(self.ensemble.ensemble_size):
            hidden = [(pack(lay.weight.detach()[m]), lay.bias.detach()[m, 0].contiguous())
                      for lay in layers[:-1]]
            out_w = layers[-1].weight.detach()[m]
            member = dict(hidden=hidden, w_mean=pack(out_w[:, :d] * prepared["scale_d"]))
            if self.ensemble.gaussian:
                member["w_lv"] = pack(out_w[:, d:])
            members.append(member)
        prepared["members"] = members
        return prepared

    def _split_weights(self, c: dict[str, Any], k: int) -> dict[str, Any]:
        """The prepared weights repeated k times along the member axis (see split_factor)."""
        if k not in c["split"]:
            rep = (lambda t: t) if k == 1 else (lambda t: t.repeat_interleave(k, 0))
            c["split"][k] = dict(
                hidden=[rep(w) for w in c["hidden"]], w_mean=rep(c["w_mean"]),
                **({"w_lv": rep(c["w_lv"]), "b_lv": rep(c["b_lv"])} if self.ensemble.gaussian else {}),
            )
        return c["split"][k]

    def rows_per_pass(self, e: int, n: int, device: torch.device) -> int:
        """Rows per member handled in one pass through all layers (n: no chunking)."""
        rows = self.chunk_rows
        if rows == 0 or n == 0 or device.type != "cpu":
            return n
        if rows is None:
            # Bound one pass's activations of the widest layer to about 16 MB: very large
            # batches then reuse cache-warm scratch buffers of bounded size instead of
            # streaming 100 MB tensors through memory.
            width = max((*self.ensemble.hidden_sizes, self.ensemble.in_dim))
            rows = max(512, int(16e6 / (e * width * 4)))
        chunks = -(-n // max(1, rows))
        return -(-n // chunks)          # equal chunks

    def _buffer(self, slot: str, shape: tuple[int, ...], dtype: torch.dtype, device: torch.device) -> Tensor:
        """A reusable scratch tensor of ``shape``: one flat buffer per slot, grown as needed."""
        need = math.prod(shape)
        key = (slot, dtype, device)
        buf = self._buffers.get(key)
        if buf is None or buf.numel() < need:
            # A normal tensor even when called under torch.inference_mode: an inference
            # tensor could not be updated in place by a later call outside that mode.
            with torch.inference_mode(False):
                buf = torch.empty(need, dtype=dtype, device=device)
            self._buffers[key] = buf
        return buf[:need].view(shape)

    @torch.no_grad()
    def __call__(self, obs: Tensor, act: Tensor, noise: Tensor | None = None) -> Tensor:
        """obs (E, N, obs_dim), act (E, N, act_dim), float32 on the model's device, noise
        (E, N, obs_dim) or None -> next states (E, N, obs_dim) float32, a fresh tensor;
        equal to :func:`reference_next_states` within the dtype's tolerance (and that function
        itself for the backend ``"reference"``, a candidate of the planning-kernel choice)."""
        if self.backend == "reference" and self.kernels() == "reference":   # one compare per call otherwise
            return reference_next_states(self.ensemble, self.normalizer, obs, act, noise)
        c = self.weights()
        e, n, d = obs.shape
        rows = self.rows_per_pass(e, n, obs.device)
        if rows >= n:
            return self._block(c, obs, act, noise)
        out = torch.empty((e, n, d), device=obs.device, dtype=torch.float32)
        for i in range(0, n, rows):
            j = min(n, i + rows)
            self._block(c, obs[:, i:j], act[:, i:j], None if noise is None else noise[:, i:j], out=out[:, i:j])
        return out

    def _block(self, c: dict[str, Any], obs: Tensor, act: Tensor, noise: Tensor | None,
               out: Tensor | None = None) -> Tensor:
        """One row chunk; the result is a fresh tensor, or is written into ``out``."""
        kernels = self.kernels()
        if kernels == "int8":
            return self._block_int8(c, obs, act, noise, out)
        if kernels == "onednn":
            return self._block_onednn(c, obs, act, noise, out)
        dt = self.dtype
        dev = obs.device
        e, n, d = obs.shape
        k = split_factor(e, n, dev)
        w = self._split_weights(c, k)
        a = act.shape[-1]
        in_dim = w["hidden"][0].shape[1]               # d + a + 1 (bias channel), padded
        x = self._buffer("in", (e, n, in_dim), torch.float32, dev)
        x[..., :d].copy_(obs)
        x[..., d:d + a].copy_(act)
        x[..., :d + a].mul_(c["in_scale"]).add_(c["in_shift"])   # (x - mu) / (sigma + eps)
        x[..., d + a] = 1.0                            # the bias channel
        x[..., d + a + 1:] = 0.0                       # padding (the buffer is reused)
        if dt != torch.float32:
            x = self._buffer("in_lp", (e, n, in_dim), dt, dev).copy_(x)
        x = x.view(e * k, n // k, in_dim)
        int_relu = dt == torch.bfloat16 and self.ensemble.activation == "relu"
        for i, wl in enumerate(w["hidden"]):
            h = self._buffer(f"h{i}", (e * k, n // k, wl.shape[-1]), dt, dev)
            torch.bmm(x, wl, out=h)                    # x @ W + b: one batched matmul per layer
            if int_relu:
                h.view(torch.int16).relu_()
            else:
                self._act_inplace(h)
            x = h
        if out is None:
            nxt = torch.add(obs, c["b_mean"])              # s + mu_D + sigma_D * b_out, float32
        else:
            nxt = torch.add(obs, c["b_mean"], out=self._buffer("nxt", (e, n, d), torch.float32, dev))
        nxt_k = nxt.view(e * k, n // k, d)
        wm = w["w_mean"]
        delta = torch.bmm(x, wm, out=self._buffer("delta", (e * k, n // k, wm.shape[-1]), dt, dev))
        nxt_k.add_(delta[..., :d])                         # + sigma_D * (h @ W_out), in float32
        if noise is not None:
            _add_noise(c, nxt, noise, torch.bmm(x, w["w_lv"]).float().add_(w["b_lv"]).view(e, n, d))
        if out is not None:
            out.copy_(nxt)
            return out
        return nxt

    def _block_int8(self, c: dict[str, Any], obs: Tensor, act: Tensor, noise: Tensor | None,
                    out: Tensor | None = None) -> Tensor:
        """One row chunk with int8 hidden layers, a loop over members.

        Each hidden layer is ``torch.ops.quantized.linear_dynamic`` (fbgemm on x86): the
        float32 input is quantized to 8 bits per call (range from its min and max,
        ``reduce_range`` to 7 bits so that AVX2 kernels without VNNI cannot saturate their
        16-bit sums), multiplied with the int8 weights in int32 and returned as float32, ReLU
        fused. The output layer and the state addition stay float32. Because the activation
        range is taken per call, the result depends (within the quantization error) on which
        rows are predicted together: row chunks or a different batch give slightly other
        numbers; the same call repeated gives the same.
        """
        x, nxt = _member_loop_start(c, obs, act, out)
        relu = self.ensemble.activation == "relu"
        for m in range(obs.shape[0]):
            h = x[m]
            for packed in c["packed"][m]:
                if relu:
                    h = torch.ops.quantized.linear_relu_dynamic(h, packed, True)
                else:
                    h = self._act_inplace(torch.ops.quantized.linear_dynamic(h, packed, True))
            nxt[m].addmm_(h, c["w_mean"][m])               # + sigma_D * (h @ W_out), float32
            if noise is not None:
                _add_noise(c, nxt[m], noise[m], torch.addmm(c["b_lv"][m], h, c["w_lv"][m]))
        return nxt

    def _block_onednn(self, c: dict[str, Any], obs: Tensor, act: Tensor, noise: Tensor | None,
                      out: Tensor | None = None) -> Tensor:
        """One row chunk through oneDNN, a loop over members (each call uses every thread, so
        no row blocks are needed): ``_linear_pointwise`` is x @ W^T + b with the activation
        fused, on weights packed by :meth:`_onednn_weights`, float32."""
        x, nxt = _member_loop_start(c, obs, act, out)
        fused = ONEDNN_ACTIVATIONS.get(self.ensemble.activation)
        linear = torch.ops.mkldnn._linear_pointwise
        for m, member in enumerate(c["members"]):
            h = x[m]
            for w, b in member["hidden"]:
                h = linear(h, w, b, fused or "none", [], "")         # act(h @ W + b)
                if fused is None:
                    self._act_inplace(h)
            nxt[m].add_(linear(h, member["w_mean"], None, "none", [], ""))   # + sigma_D * (h @ W_out)
            if noise is not None:
                _add_noise(c, nxt[m], noise[m], linear(h, member["w_lv"], None, "none", [], "").add_(c["b_lv"][m]))
        return nxt

    def __setstate__(self, state: dict[str, Any]) -> None:
        # the kernels belong to the machine that unpickles (a Ray worker may have another CPU)
        state["backend"] = cpu_gemm_backend()
        self.__dict__.update(state)

    def __getstate__(self) -> dict[str, Any]:
        # prepared weights and buffers are rebuilt on demand; packed int8 weights do not copy
        state = self.__dict__.copy()
        state.update(_prepared={}, _buffers={})
        return state
