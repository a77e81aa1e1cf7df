"""A linear layer whose forward and backward matmuls run on oneDNN, for SAC's small networks.

On AMD CPUs MKL runs its AVX2 code even where the CPU has AVX-512, while oneDNN picks its
kernels by the instruction-set flags (:func:`mbrl_lib.hardware.cpu_gemm_backend`). For the
256 x 256 x 256 products of a SAC update on a Zen 5 EPYC at one thread, oneDNN's linear took
210 us against MKL's 431 (``F.linear`` and ``torch.bmm`` alike); a SAC update makes about
twenty such products. :func:`onednn_linear` computes ``x @ weight.T + bias`` exactly as
``F.linear`` does, with a backward of its own (oneDNN's linear has none in autograd):

* ``grad_x = grad_y @ weight`` -- a linear with weight ``weight.T``;
* ``grad_weight = grad_y.T @ x`` -- a linear of ``grad_y.T`` with weight ``x.T``;
* ``grad_bias = grad_y.sum(0)``.

The sums run in another order than MKL's, so results agree with ``F.linear`` to float32
rounding, not bit for bit (tested in ``tests/test_sac.py``).

>>> import torch
>>> x, w, b = torch.randn(8, 5), torch.randn(3, 5), torch.randn(3)
>>> torch.allclose(onednn_linear(x, w, b), torch.nn.functional.linear(x, w, b), atol=1e-5)
True
"""

from __future__ import annotations

import torch
from torch import Tensor


def available() -> bool:
    """Whether this torch has oneDNN (``torch.backends.mkldnn``) on CPU."""
    return bool(torch.backends.mkldnn.is_available())


def _linear(x: Tensor, weight: Tensor, bias: Tensor | None) -> Tensor:
    return torch.ops.mkldnn._linear_pointwise(x, weight, bias, "none", [], "")


class _OneDNNLinear(torch.autograd.Function):
    @staticmethod
    def forward(ctx, x: Tensor, weight: Tensor, bias: Tensor | None) -> Tensor:  # noqa: ANN001
        # oneDNN reads a transposed (non-contiguous) weight as fast as a contiguous one, but not
        # a transposed input: inputs are made contiguous, weights passed as they come
        x = x.contiguous()
        ctx.save_for_backward(x, weight)
        ctx.has_bias = bias is not None
        return _linear(x, weight, None if bias is None else bias.contiguous())

    @staticmethod
    def backward(ctx, grad_y: Tensor):  # noqa: ANN001, ANN205
        x, weight = ctx.saved_tensors
        grad_y = grad_y.contiguous()
        grad_x = grad_w = grad_b = None
        if ctx.needs_input_grad[0]:
            grad_x = _linear(grad_y, weight.t(), None)                       # (B, out) @ (out, in)
        if ctx.needs_input_grad[1]:
            grad_w = _linear(grad_y.t().contiguous(), x.t(), None)           # (out, B) @ (B, in)
        if ctx.has_bias and ctx.needs_input_grad[2]:
            grad_b = grad_y.sum(0)
        return grad_x, grad_w, grad_b


def onednn_linear(x: Tensor, weight: Tensor, bias: Tensor | None = None) -> Tensor:
    """``F.linear(x, weight, bias)`` for x (B, in), weight (out, in), bias (out,), float32 on
    CPU, with both passes on oneDNN."""
    return _OneDNNLinear.apply(x, weight, bias)


__all__ = ["available", "onednn_linear"]
