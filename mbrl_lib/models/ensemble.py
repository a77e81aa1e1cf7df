"""A fused ensemble of MLPs: every layer of every member is applied with one batched matmul.

The weights of layer l are stored as one (E, in, out) tensor and its biases as (E, 1, out),
so ``torch.baddbmm(bias, x, weight)`` computes ``x[e] @ weight[e] + bias[e]`` for all E
members in a single call. The cost of a forward is then the same number of kernel launches
whatever the ensemble size, which is what makes imagining E x K x H rollouts cheap.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence

import torch
import torch.nn.functional as F
from torch import Tensor, nn

# name -> (out-of-place function used in training, in-place function used in inference)
ACTIVATIONS: dict[str, tuple[Callable[[Tensor], Tensor], Callable[[Tensor], Tensor]]] = {
    "relu": (F.relu, torch.relu_),
    "tanh": (torch.tanh, torch.tanh_),
    "silu": (F.silu, lambda x: F.silu(x, inplace=True)),
    "swish": (F.silu, lambda x: F.silu(x, inplace=True)),  # swish(x) = x * sigmoid(x) = silu
    "elu": (F.elu, lambda x: F.elu(x, inplace=True)),
}


def check_activation(activation: str) -> str:
    """Return ``activation`` lower-cased, or raise ValueError listing the valid choices."""
    if not isinstance(activation, str) or activation.lower() not in ACTIVATIONS:
        raise ValueError(
            f"activation must be one of {sorted(ACTIVATIONS)}, got {activation!r}"
        )
    return activation.lower()


def bound_logvar(raw: Tensor, min_logvar: Tensor, max_logvar: Tensor) -> Tensor:
    """Soft-bound a raw log-variance into (min_logvar, max_logvar), PETS appendix A.1.

    logvar = max - softplus(max - raw), then logvar = min + softplus(logvar - min).
    Smooth, so the gradient never vanishes as a hard clamp's would; the result is at most
    ``max + softplus(min - max)`` (above max by about exp(-(max - min)), 3e-5 for the
    defaults) and at least min, for any finite raw.
    """
    logvar = max_logvar - F.softplus(max_logvar - raw)
    return min_logvar + F.softplus(logvar - min_logvar)


def split_factor(ensemble_size: int, rows: int, device: torch.device) -> int:
    """How many row blocks to cut each member's batch into for an even CPU thread load.

    On CPU, ``torch.bmm`` hands whole batch items to threads, so E = 3 members on 2 threads
    keep one thread idle a third of the time. Cutting each member's N rows into k blocks
    (E * k batch items, k = T / gcd(E, T) for T threads) evens the load; the weights are
    repeated k times along the batch axis (small next to the activations). Returns 1 (no
    cutting) off CPU, when k does not divide N, or when the blocks would be under 32 rows.
    """
    if device.type != "cpu":
        return 1
    threads = torch.get_num_threads()
    k = threads // math.gcd(ensemble_size, threads)
    if k <= 1 or rows % k or rows // k < 32:
        return 1
    return k


def ensemble_baddbmm(bias: Tensor, x: Tensor, weight: Tensor, k: int = 1) -> Tensor:
    """bias[e] + x[e] @ weight[e] for every member e as one batched matmul.

    Args:
        bias: (E, 1, out) or (E, N, out); x: (E, N, in); weight: (E, in, out).
        k: row blocks per member (see :func:`split_factor`); the result is the same.

    Returns:
        (E, N, out).
    """
    if k == 1:
        return torch.baddbmm(bias, x, weight)
    e, n, _ = x.shape
    out = torch.baddbmm(bias.repeat_interleave(k, 0) if bias.shape[1] == 1 else bias.reshape(e * k, n // k, -1),
                        x.reshape(e * k, n // k, x.shape[2]), weight.repeat_interleave(k, 0))
    return out.view(e, n, weight.shape[2])


class EnsembleLinear(nn.Module):
    """E independent affine maps applied at once: (E, N, in) -> (E, N, out).

    Parameters: ``weight`` (E, in, out) and ``bias`` (E, 1, out). Each member is initialized
    independently like ``nn.Linear`` (uniform in +-1/sqrt(in) for weights and biases).
    """

    def __init__(self, ensemble_size: int, in_dim: int, out_dim: int,
                 generator: torch.Generator | None = None):
        super().__init__()
        self.ensemble_size, self.in_dim, self.out_dim = ensemble_size, in_dim, out_dim
        self.weight = nn.Parameter(torch.empty(ensemble_size, in_dim, out_dim))
        self.bias = nn.Parameter(torch.empty(ensemble_size, 1, out_dim))
        self.reset_parameters(generator)

    @torch.no_grad()
    def reset_parameters(self, generator: torch.Generator | None = None) -> None:
        """Draw fresh weights, independently for every member (PyTorch's nn.Linear default)."""
        bound = 1.0 / math.sqrt(self.in_dim)
        self.weight.uniform_(-bound, bound, generator=generator)
        self.bias.uniform_(-bound, bound, generator=generator)

    def forward(self, x: Tensor) -> Tensor:
        """x: (E, N, in) -> (E, N, out); one torch.baddbmm call (see :func:`ensemble_baddbmm`)."""
        return ensemble_baddbmm(self.bias, x, self.weight, split_factor(x.shape[0], x.shape[1], x.device))

    def extra_repr(self) -> str:
        return f"ensemble_size={self.ensemble_size}, in_dim={self.in_dim}, out_dim={self.out_dim}"


class EnsembleMLP(nn.Module):
    """E independently initialized MLPs evaluated together.

    Args:
        ensemble_size: number of members E (>= 1).
        in_dim: input size.
        out_dim: output size (of the mean, for the Gaussian head).
        hidden_sizes: widths of the hidden layers, e.g. (250, 250); may be empty (linear model).
        activation: one of relu, tanh, silu (= swish), elu.
        gaussian: if True the last layer outputs a mean and a raw log-variance per output and
            :meth:`forward` returns ``(mean, logvar)`` with logvar soft-bounded by
            :func:`bound_logvar` (PETS, Chua et al. 2018).
        min_logvar, max_logvar: initial bounds of the log-variance (Gaussian head only).
        learn_logvar_bounds: if True (PETS) the bounds are parameters of shape (out_dim,),
            shared by the members, trained with the small penalty
            ``coef * (max_logvar.sum() - min_logvar.sum())`` that the training loss adds (see
            :meth:`logvar_bound_penalty`); if False they are fixed buffers.
        generator: optional torch.Generator for a reproducible initialization.
    """

    def __init__(
        self,
        ensemble_size: int,
        in_dim: int,
        out_dim: int,
        hidden_sizes: Sequence[int] = (250, 250),
        activation: str = "relu",
        gaussian: bool = False,
        min_logvar: float = -10.0,
        max_logvar: float = 0.5,
        learn_logvar_bounds: bool = True,
        generator: torch.Generator | None = None,
    ):
        super().__init__()
        for name, v in (("ensemble_size", ensemble_size), ("in_dim", in_dim), ("out_dim", out_dim)):
            if not isinstance(v, int) or isinstance(v, bool) or v < 1:
                raise ValueError(f"{name} must be an int >= 1, got {v!r}")
        hidden = tuple(hidden_sizes)
        if not all(isinstance(h, int) and not isinstance(h, bool) and h >= 1 for h in hidden):
            raise ValueError(f"hidden_sizes must be a sequence of ints >= 1, got {hidden_sizes!r}")
        self.activation = check_activation(activation)
        if gaussian and not min_logvar < max_logvar:
            raise ValueError(
                f"min_logvar must be < max_logvar, got min_logvar={min_logvar}, max_logvar={max_logvar}"
            )
        self.ensemble_size, self.in_dim, self.out_dim = ensemble_size, in_dim, out_dim
        self.hidden_sizes = hidden
        self.gaussian = bool(gaussian)
        self.learn_logvar_bounds = bool(learn_logvar_bounds)
        self._act, self._act_inplace = ACTIVATIONS[self.activation]

        sizes = (in_dim, *hidden, out_dim * (2 if self.gaussian else 1))
        self.layers = nn.ModuleList(
            EnsembleLinear(ensemble_size, a, b, generator=generator) for a, b in zip(sizes[:-1], sizes[1:], strict=True)
        )
        if self.gaussian:
            lo = torch.full((out_dim,), float(min_logvar))
            hi = torch.full((out_dim,), float(max_logvar))
            if self.learn_logvar_bounds:
                self.min_logvar = nn.Parameter(lo)
                self.max_logvar = nn.Parameter(hi)
            else:
                self.register_buffer("min_logvar", lo)
                self.register_buffer("max_logvar", hi)

    def reset_parameters(self, generator: torch.Generator | None = None) -> None:
        """Re-draw every member's weights independently (bounds are left as they are)."""
        for layer in self.layers:
            layer.reset_parameters(generator)

    def _check_input(self, x: Tensor, shared: bool) -> None:
        want = f"(N, {self.in_dim})" if shared else f"({self.ensemble_size}, N, {self.in_dim})"
        if not isinstance(x, Tensor):
            raise TypeError(f"x must be a torch.Tensor of shape {want}, got {type(x).__name__}")
        ok = (x.dim() == 2 and x.shape[1] == self.in_dim) if shared else (
            x.dim() == 3 and x.shape[0] == self.ensemble_size and x.shape[2] == self.in_dim)
        if not ok:
            raise ValueError(f"x must have shape {want}, got {tuple(x.shape)}")

    def _head(self, out: Tensor) -> Tensor | tuple[Tensor, Tensor]:
        if not self.gaussian:
            return out
        mean, raw = out[..., : self.out_dim], out[..., self.out_dim:]
        return mean, bound_logvar(raw, self.min_logvar, self.max_logvar)

    def forward(self, x: Tensor) -> Tensor | tuple[Tensor, Tensor]:
        """Member e applied to x[e].

        Args:
            x: (E, N, in_dim).

        Returns:
            (E, N, out_dim), or ``(mean, logvar)``, both (E, N, out_dim), for the Gaussian head.
        """
        self._check_input(x, shared=False)
        act = self._activation_fn(x)
        h = x
        last = len(self.layers) - 1
        for i, layer in enumerate(self.layers):
            h = layer(h)  # one baddbmm for all members
            if i < last:
                h = act(h)
        return self._head(h)

    def _activation_fn(self, x: Tensor) -> Callable[[Tensor], Tensor]:
        # Without autograd the activation can overwrite the fresh matmul output in place
        # (saves one allocation and one memory pass per layer).
        grad = torch.is_grad_enabled() and (
            x.requires_grad or any(p.requires_grad for p in self.parameters()))
        return self._act if grad else self._act_inplace

    def forward_shared(self, x: Tensor) -> Tensor | tuple[Tensor, Tensor]:
        """Every member applied to the same input, without copying the input E times.

        The first layer runs as ONE (N, in) @ (in, E * h1) matmul against the members' first
        weights laid side by side (a copy of the small weight tensor, not of x); its
        (N, E, h1) result is viewed as (E, N, h1) and the remaining layers run as in
        :meth:`forward`.

        Args:
            x: (N, in_dim).

        Returns:
            (E, N, out_dim), or ``(mean, logvar)`` for the Gaussian head.
        """
        self._check_input(x, shared=True)
        first = self.layers[0]
        e, d_in, d_out = first.weight.shape
        w_side = first.weight.permute(1, 0, 2).reshape(d_in, e * d_out)   # (in, E*h1)
        b_side = first.bias.permute(1, 0, 2).reshape(1, e * d_out)        # (1, E*h1)
        h = torch.addmm(b_side, x, w_side).view(x.shape[0], e, d_out).transpose(0, 1)
        act = self._activation_fn(x)
        last = len(self.layers) - 1
        for i, layer in enumerate(self.layers):
            if i > 0:
                h = layer(h)
            if i < last:
                h = act(h)
        return self._head(h)

    def logvar_bound_penalty(self) -> Tensor:
        """PETS regularizer sum(max_logvar) - sum(min_logvar) (0 when not learned/Gaussian).

        Multiplied by a small coefficient (0.01 in PETS) and added to the NLL it pulls the
        learned bounds towards each other, so they stay close to the log-variances the data
        really needs instead of drifting to where the soft bounds no longer bound anything.
        """
        if not (self.gaussian and self.learn_logvar_bounds):
            return self.layers[0].bias.new_zeros(())
        return self.max_logvar.sum() - self.min_logvar.sum()

    def extra_repr(self) -> str:
        return (f"ensemble_size={self.ensemble_size}, in_dim={self.in_dim}, out_dim={self.out_dim}, "
                f"hidden_sizes={self.hidden_sizes}, activation={self.activation!r}, gaussian={self.gaussian}")
