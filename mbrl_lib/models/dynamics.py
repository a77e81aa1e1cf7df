"""The learned dynamics model: an ensemble predicting normalized state changes.

Given the statistics of :class:`~mbrl_lib.models.normalizer.Normalizer`, member e predicts

    s' = s + mu_Delta + sigma_Delta * f_e((s - mu_s) / (sigma_s + eps), (a - mu_a) / (sigma_a + eps))

(the model of both assignments, and of chapter 2 of the book, eqs. (2.1)-(2.2)) and is trained
on the normalized change: || Normalize(s' - s) - f_e(s, a) ||^2 (the loss, eq. (2.3)), with Adam.

Checkpointing: ``state_dict()`` holds the network, the logvar bounds and the normalizer;
the Adam state is saved with :meth:`DynamicsModel.optimizer_state_dict` and restored with
:meth:`DynamicsModel.load_optimizer_state_dict`. :meth:`DynamicsModel.checkpoint` /
:meth:`DynamicsModel.load_checkpoint` / :meth:`DynamicsModel.from_checkpoint` bundle both with
the constructor arguments.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
import torch
from torch import Tensor, nn
from tqdm.auto import tqdm

from mbrl_lib.errors import NumericalError
from mbrl_lib.hardware import CPU_GEMM_BACKENDS
from mbrl_lib.models.ensemble import EnsembleMLP, check_activation
from mbrl_lib.models.inference import FusedInference
from mbrl_lib.models.normalizer import Normalizer

GeneratorLike = torch.Generator | np.random.Generator | int | None

@dataclass
class TrainResult:
    """What one :meth:`DynamicsModel.train_steps` call did.

    It also behaves as the list of per-step losses (``len``, indexing, iteration), so code
    written against ``train_steps(...) -> list[float]`` keeps working.

    Attributes:
        losses: training loss of every step taken, mean over members (MSE on normalized
            deltas; Gaussian head: the NLL term, without the bound penalty).
        val_losses: validation MSE on normalized deltas (mean over members) at each evaluation.
        val_steps: number of steps taken before each evaluation (0 = before training).
        member_val_losses: per evaluation, the list of the E members' validation MSEs.
        best_val_loss: the lowest of ``val_losses`` (None without validation).
        best_step: the ``val_steps`` entry of the best evaluation; its weights were restored.
        stopped_early: True if patience ran out before ``num_steps``.
        num_steps: steps actually taken.
        train_size, val_size: rows used for training and held out.
        val_indices: rows of the data held out for validation (None without validation).
        member_best_val_losses, member_best_steps: with ``early_stopping="member"``, each
            member's best validation MSE and the step of the weights it was restored to (then
            ``best_val_loss`` is their mean, ``best_step`` the latest of them).
    """

    losses: list[float]
    val_losses: list[float] = field(default_factory=list)
    val_steps: list[int] = field(default_factory=list)
    member_val_losses: list[list[float]] = field(default_factory=list)
    best_val_loss: float | None = None
    best_step: int | None = None
    stopped_early: bool = False
    num_steps: int = 0
    train_size: int = 0
    val_size: int = 0
    val_indices: np.ndarray | None = None
    member_best_val_losses: list[float] = field(default_factory=list)
    member_best_steps: list[int] = field(default_factory=list)

    def __len__(self) -> int:
        return len(self.losses)

    def __getitem__(self, i):  # noqa: ANN001 - int or slice, like a list
        return self.losses[i]

    def __iter__(self):
        return iter(self.losses)


def _check_positive_int(name: str, v: object, minimum: int = 1) -> int:
    if not isinstance(v, int | np.integer) or isinstance(v, bool) or v < minimum:
        raise ValueError(f"{name} must be an int >= {minimum}, got {v!r}")
    return int(v)


def _torch_generator(generator: GeneratorLike) -> torch.Generator | None:
    """A CPU torch.Generator from a torch/numpy generator or int seed; None -> global RNG."""
    if generator is None:
        return None
    if isinstance(generator, torch.Generator):
        return generator
    if isinstance(generator, np.random.Generator):
        return torch.Generator().manual_seed(int(generator.integers(0, 2**63 - 1)))
    if isinstance(generator, int | np.integer) and not isinstance(generator, bool):
        return torch.Generator().manual_seed(int(generator))
    raise TypeError(
        "generator must be a torch.Generator, numpy.random.Generator, int seed or None, "
        f"got {type(generator).__name__}"
    )


def _extract_arrays(data: Any) -> dict[str, Any]:
    """obs/act/next_obs from a buffer with ``.all()`` or from a mapping of arrays."""
    if hasattr(data, "all") and callable(data.all) and not isinstance(data, Mapping | np.ndarray | Tensor):
        data = data.all()
    if not isinstance(data, Mapping):
        raise TypeError(
            "data must be a replay buffer (with .all()) or a dict with keys obs, act, next_obs, "
            f"got {type(data).__name__}"
        )
    missing = [k for k in ("obs", "act", "next_obs") if k not in data]
    if missing:
        raise ValueError(f"data is missing the key(s) {missing}; it has {sorted(data)}")
    return {k: data[k] for k in ("obs", "act", "next_obs")}


class _EpochBatches:
    """Batches of passes over ``n`` rows: each pass a fresh permutation per member, cut into
    ``(members, batch_size)`` index blocks (the last block of a pass smaller)."""

    def __init__(self, members: int, n: int, batch_size: int, gen: torch.Generator | None) -> None:
        self.members, self.n, self.batch_size, self.gen = members, n, batch_size, gen
        self.perm: Tensor | None = None
        self.at = n

    def next(self) -> Tensor:
        if self.at >= self.n:
            self.perm = torch.stack([torch.randperm(self.n, generator=self.gen) for _ in range(self.members)])
            self.at = 0
        block = self.perm[:, self.at : self.at + self.batch_size]
        self.at += self.batch_size
        return block


class DynamicsModel(nn.Module):
    """Ensemble dynamics model with delta prediction, normalization and its Adam optimizer.

    Args:
        obs_dim, act_dim: sizes of states and actions.
        ensemble_size: number of members E.
        hidden_sizes: hidden widths of every member.
        activation: relu, tanh, silu/swish or elu.
        gaussian: Gaussian head (mean and bounded log-variance, PETS) instead of a
            deterministic one.
        learning_rate: Adam step size.
        device: where parameters, normalizer and all computation live.
        weight_decay: Adam weight decay (L2), 0 by default.
        min_logvar, max_logvar, learn_logvar_bounds: Gaussian head, see
            :class:`~mbrl_lib.models.ensemble.EnsembleMLP`.
        logvar_penalty: coefficient of the PETS bound penalty added to the Gaussian NLL.
        eps: the normalizer's eps.
        seed: seed of the weight initialization (None: torch's global RNG).

    Attributes: ``ensemble_size, obs_dim, act_dim``, ``device`` and ``dtype`` (of the
    parameters), ``inference_dtype``, ``ensemble`` (the :class:`EnsembleMLP`), ``normalizer``,
    ``optimizer`` (created once here; its state carries over between ``train_steps`` calls,
    the warm start of Algorithm 1), ``config`` (the constructor arguments),
    ``inference_chunk_rows`` (CPU inference handles this many rows per member per pass
    through all layers, bounding scratch memory for huge batches; None = automatic (about
    16 MB of activations per pass), 0 = everything in one pass).

    Predictions run on :class:`~mbrl_lib.models.inference.FusedInference`; the plain formula
    they are tested equal to is :func:`~mbrl_lib.models.inference.reference_next_states`.
    """

    def __init__(
        self,
        obs_dim: int,
        act_dim: int,
        ensemble_size: int = 3,
        hidden_sizes: Sequence[int] = (250, 250),
        activation: str = "relu",
        gaussian: bool = False,
        learning_rate: float = 1e-3,
        device: str | torch.device = "cpu",
        weight_decay: float = 0.0,
        min_logvar: float = -10.0,
        max_logvar: float = 0.5,
        learn_logvar_bounds: bool = True,
        logvar_penalty: float = 0.01,
        eps: float = 1e-8,
        seed: int | None = None,
    ):
        super().__init__()
        obs_dim = _check_positive_int("obs_dim", obs_dim)
        act_dim = _check_positive_int("act_dim", act_dim)
        ensemble_size = _check_positive_int("ensemble_size", ensemble_size)
        activation = check_activation(activation)
        if not (isinstance(learning_rate, float | int) and learning_rate > 0):
            raise ValueError(f"learning_rate must be a positive number, got {learning_rate!r}")
        if not weight_decay >= 0:
            raise ValueError(f"weight_decay must be >= 0, got {weight_decay!r}")
        if not logvar_penalty >= 0:
            raise ValueError(f"logvar_penalty must be >= 0, got {logvar_penalty!r}")
        self.config: dict[str, Any] = dict(
            obs_dim=obs_dim, act_dim=act_dim, ensemble_size=ensemble_size,
            hidden_sizes=tuple(int(h) for h in hidden_sizes), activation=activation,
            gaussian=bool(gaussian), learning_rate=float(learning_rate), weight_decay=float(weight_decay),
            min_logvar=float(min_logvar), max_logvar=float(max_logvar),
            learn_logvar_bounds=bool(learn_logvar_bounds), logvar_penalty=float(logvar_penalty),
            eps=float(eps), seed=seed,
        )
        self.obs_dim, self.act_dim, self.ensemble_size = obs_dim, act_dim, ensemble_size
        self.gaussian = bool(gaussian)
        self.logvar_penalty = float(logvar_penalty)
        gen = torch.Generator().manual_seed(seed) if seed is not None else None
        self.ensemble = EnsembleMLP(
            ensemble_size, obs_dim + act_dim, obs_dim, hidden_sizes, activation=activation,
            gaussian=gaussian, min_logvar=min_logvar, max_logvar=max_logvar,
            learn_logvar_bounds=learn_logvar_bounds, generator=gen,
        )
        self.normalizer = Normalizer(obs_dim, act_dim, eps=eps)
        # The members that rollouts draw from (MBPO's "elites", the best by held-out loss); all
        # of them until set_elites says otherwise. A buffer, so checkpoints carry it.
        self.register_buffer("elite_mask", torch.ones(ensemble_size, dtype=torch.bool))
        self.to(torch.device(device))
        self.optimizer = torch.optim.Adam(self.parameters(), lr=learning_rate, weight_decay=weight_decay)
        self._engine = FusedInference(self.ensemble, self.normalizer)

    # ------------------------------------------------------------------ properties
    @property
    def device(self) -> torch.device:
        return self.ensemble.layers[0].weight.device

    @property
    def dtype(self) -> torch.dtype:
        return self.ensemble.layers[0].weight.dtype

    # ------------------------------------------------------------------ normalizer
    def update_normalizer(self, obs: np.ndarray | Tensor, act: np.ndarray | Tensor,
                          next_obs: np.ndarray | Tensor) -> None:
        """Refit the normalization statistics from the WHOLE data set (N rows each).

        Args: obs (N, obs_dim), act (N, act_dim), next_obs (N, obs_dim), numpy or torch.
        """
        self.normalizer.fit(obs, act, next_obs)

    def update_normalizer_from(self, data: Any) -> None:
        """:meth:`update_normalizer` from a replay buffer (``.all()``) or dict of arrays."""
        d = _extract_arrays(data)
        self.update_normalizer(d["obs"], d["act"], d["next_obs"])

    # ------------------------------------------------------------------ inference
    # The fast path lives in models/inference.py (FusedInference), next to the plain
    # reference_next_states it is tested equal to.
    @property
    def inference_dtype(self) -> torch.dtype:
        """Matmul dtype of :meth:`predict` / :meth:`predict_members` (see :meth:`set_inference_dtype`)."""
        return self._engine.dtype

    @property
    def inference_chunk_rows(self) -> int | None:
        """CPU inference handles this many rows per member per pass through all layers;
        None = automatic (about 16 MB of activations per pass), 0 = one pass."""
        return self._engine.chunk_rows

    @inference_chunk_rows.setter
    def inference_chunk_rows(self, rows: int | None) -> None:
        if rows is not None and not (isinstance(rows, int) and rows >= 0):
            raise ValueError(f"inference_chunk_rows must be None or an int >= 0, got {rows!r}")
        self._engine.chunk_rows = rows

    @property
    def inference_backend(self) -> str:
        """The CPU kernels of float32 predictions, ``"bmm"`` or ``"onednn"``:
        :func:`~mbrl_lib.hardware.cpu_gemm_backend` picks them per CPU (``MBRL_CPU_GEMM``
        overrides); both compute the same function, tested equal to the reference."""
        return self._engine.backend

    @inference_backend.setter
    def inference_backend(self, backend: str) -> None:
        # "reference": float32 through the plain reference_next_states (slow, for comparisons)
        if backend not in (*CPU_GEMM_BACKENDS, "reference"):
            raise ValueError(f"inference_backend must be 'bmm', 'onednn' or 'reference', got {backend!r}")
        if backend == "onednn" and not torch.backends.mkldnn.is_available():
            raise ValueError("inference_backend 'onednn' needs a torch built with oneDNN (mkldnn)")
        self._engine.backend = backend

    @property
    def preferred_cpu_rows_per_call(self) -> int | None:
        """Most rows per member a planner should hand one prediction on CPU, or None for no
        preference (planning then uses its own block size); see
        :meth:`~mbrl_lib.models.inference.FusedInference.preferred_rows_per_call`."""
        return self._engine.preferred_rows_per_call()

    def inference_kernels(self, dtype: torch.dtype | None = None) -> str:
        """What a prediction in ``dtype`` (default: :attr:`inference_dtype`) multiplies with
        here: ``"int8"`` (fbgemm), ``"onednn"`` or ``"bmm"``."""
        return self._engine.kernels(dtype)

    def set_inference_dtype(self, dtype: torch.dtype) -> None:
        """Choose the matmul dtype of :meth:`predict` / :meth:`predict_members`.

        ``torch.bfloat16`` runs the hidden layers on cached bf16 copies of the weights (AMX
        on recent Xeons, tensor cores on GPUs); the input normalization and the final
        ``s + delta`` stay in float32, and outputs are float32. The copies are refreshed
        automatically whenever a parameter or a normalizer statistic changes (training step,
        update_normalizer, load_state_dict, .to()). Training always runs in float32.
        ``torch.qint8`` (CPU only) runs the hidden layers with int8 weights and dynamically
        quantized int8 activations (see :mod:`mbrl_lib.models.inference`).
        """
        self._engine.set_dtype(dtype)

    def invalidate_inference_cache(self) -> None:
        """Force a rebuild of the cached inference weights at the next prediction.

        Needed only after changing weights in a way torch does not count, e.g. through
        ``param.data`` (training, update_normalizer, load_state_dict and .to() are tracked).
        """
        self._engine.invalidate()

    @property
    def elite_indices(self) -> list[int]:
        """The members rollouts draw from (every member unless :meth:`set_elites` chose some)."""
        return [int(i) for i in torch.nonzero(self.elite_mask).flatten()]

    def set_elites(self, indices: Sequence[int] | None) -> None:
        """Restrict random-member rollouts and ensemble means to these members (None: all).

        Example:
            >>> m = DynamicsModel(obs_dim=2, act_dim=1, ensemble_size=4, hidden_sizes=(8,), seed=0)
            >>> m.set_elites([3, 1]); m.elite_indices
            [1, 3]
        """
        mask = torch.zeros(self.ensemble_size, dtype=torch.bool, device=self.elite_mask.device)
        if indices is None:
            mask[:] = True
        else:
            chosen = sorted({int(i) for i in indices})
            if not chosen or chosen[0] < 0 or chosen[-1] >= self.ensemble_size:
                raise ValueError(f"elites must be member indices in [0, {self.ensemble_size}), got {list(indices)}")
            mask[chosen] = True
        self.elite_mask.copy_(mask)

    def select_elites(self, num_elites: int, member_losses: Sequence[float]) -> list[int]:
        """Make the ``num_elites`` members with the lowest held-out losses the elites (MBPO keeps
        5 of 7 by validation MSE); ties go to the lower index. Returns them, in index order."""
        num_elites = _check_positive_int("num_elites", num_elites)
        if num_elites > self.ensemble_size:
            raise ValueError(f"num_elites={num_elites} exceeds the ensemble's {self.ensemble_size} members")
        if len(member_losses) != self.ensemble_size:
            raise ValueError(f"member_losses has {len(member_losses)} entries for {self.ensemble_size} members")
        order = sorted(range(self.ensemble_size), key=lambda i: (float(member_losses[i]), i))
        self.set_elites(order[:num_elites])
        return self.elite_indices

    def clear_inference_cache(self) -> None:
        """Free the cached inference weights and scratch buffers (rebuilt on demand)."""
        self._engine.clear()

    def load_state_dict(self, state_dict: Mapping[str, Any], strict: bool = True, assign: bool = False):
        """nn.Module.load_state_dict; also refreshes the cached inference weights. A state saved
        before models had elites (no ``elite_mask``) loads with every member an elite."""
        if "elite_mask" not in state_dict:
            state_dict = {**state_dict, "elite_mask": torch.ones(self.ensemble_size, dtype=torch.bool)}
        out = super().load_state_dict(state_dict, strict=strict, assign=assign)
        self._engine.invalidate()
        return out

    def _infer(self, obs: Tensor, act: Tensor, sample: bool,
               generator: torch.Generator | None) -> Tensor:
        """obs (E, N, obs_dim), act (E, N, act_dim), float32 on the model's device -> next
        states (E, N, obs_dim) float32, through :class:`FusedInference`."""
        noise = None
        if sample and self.gaussian:   # drawn at once: the result does not depend on chunking
            noise = torch.randn(obs.shape, generator=generator, device=obs.device, dtype=torch.float32)
        return self._engine(obs, act, noise)

    def _as_input(self, name: str, x: Any, dim: int) -> Tensor:
        if not isinstance(x, Tensor):
            if isinstance(x, np.ndarray | list | tuple):
                x = torch.as_tensor(np.asarray(x, dtype=np.float32))
            else:
                raise TypeError(f"{name} must be a torch.Tensor or numpy array, got {type(x).__name__}")
        if x.dim() < 1 or x.shape[-1] != dim:
            raise ValueError(f"{name} must have shape (..., {dim}), got {tuple(x.shape)}")
        if x.device != self.device or x.dtype != torch.float32:
            x = x.to(self.device, torch.float32)
        return x

    def predict(self, obs: Tensor | np.ndarray, act: Tensor | np.ndarray,
                reduce: Literal["none", "mean"] = "none", sample: bool = False,
                generator: torch.Generator | None = None) -> Tensor:
        """Next states from every member for the same inputs.

        Args:
            obs: (*B, obs_dim) states (any leading batch shape, also none).
            act: (*B, act_dim) actions.
            reduce: "none" -> (E, *B, obs_dim) one prediction per member; "mean" -> their
                mean, (*B, obs_dim).
            sample, generator: as in :meth:`predict_members`.

        Returns:
            float32 tensor on the model's device.
        """
        if reduce not in ("none", "mean"):
            raise ValueError(f"reduce must be 'none' or 'mean', got {reduce!r}")
        obs = self._as_input("obs", obs, self.obs_dim)
        act = self._as_input("act", act, self.act_dim)
        if obs.shape[:-1] != act.shape[:-1]:
            raise ValueError(
                f"obs and act must have the same batch shape, got obs {tuple(obs.shape)} and act {tuple(act.shape)}"
            )
        batch = obs.shape[:-1]
        n, e = math.prod(batch), self.ensemble_size
        with torch.no_grad():
            nxt = self._infer(obs.reshape(1, n, self.obs_dim).expand(e, n, self.obs_dim),
                              act.reshape(1, n, self.act_dim).expand(e, n, self.act_dim),
                              sample, generator)
        nxt = nxt.view(e, *batch, self.obs_dim)
        return nxt.mean(dim=0) if reduce == "mean" else nxt

    def predict_members(self, obs: Tensor, act: Tensor, sample: bool = False,
                        generator: torch.Generator | None = None) -> Tensor:
        """Member e applied to obs[e], act[e]: the imagination step of planning.

        Args:
            obs: (E, *B, obs_dim) float tensor (ideally float32 on the model's device).
            act: (E, *B, act_dim).
            sample: with a Gaussian head, draw s' from the predicted distribution
                (normal in normalized-delta space); otherwise (and always for the
                deterministic head) return the mean.
            generator: torch.Generator on the model's device for the sampling noise.

        Returns:
            (E, *B, obs_dim) float32 next states. One batched matmul per layer for all
            members, no Python loop over members, no numpy, no gradient.
        """
        e = self.ensemble_size
        if not isinstance(obs, Tensor) or not isinstance(act, Tensor):
            raise TypeError("obs and act must be torch tensors of shape (E, *B, dim)")
        if obs.dim() < 2 or obs.shape[0] != e or obs.shape[-1] != self.obs_dim:
            raise ValueError(f"obs must have shape ({e}, *B, {self.obs_dim}), got {tuple(obs.shape)}")
        if act.shape[:-1] != obs.shape[:-1] or act.shape[-1] != self.act_dim:
            raise ValueError(
                f"act must have shape {(*obs.shape[:-1], self.act_dim)} to match obs, got {tuple(act.shape)}"
            )
        dev = self.device
        if obs.device != dev or obs.dtype != torch.float32:
            obs = obs.to(dev, torch.float32)
        if act.device != dev or act.dtype != torch.float32:
            act = act.to(dev, torch.float32)
        batch = obs.shape[1:-1]
        n = math.prod(batch)
        with torch.no_grad():
            nxt = self._infer(obs.reshape(e, n, self.obs_dim), act.reshape(e, n, self.act_dim),
                              sample, generator)
        return nxt.view(e, *batch, self.obs_dim)

    # ------------------------------------------------------------------ training
    def _member_losses(self, x: Tensor, y: Tensor) -> tuple[Tensor, Tensor]:
        """x (E, B, in) normalized inputs, y (E, B, obs_dim) normalized deltas ->
        (objective summed over members incl. penalty, per-member data loss (E,))."""
        out = self.ensemble(x)
        if self.gaussian:
            mean, logvar = out
            # Gaussian NLL per component up to constants: (mu - y)^2 / var + log var (PETS eq. 1)
            per = ((mean - y).square() * torch.exp(-logvar) + logvar).mean(dim=(1, 2))
            total = per.sum() + self.logvar_penalty * self.ensemble.logvar_bound_penalty()
        else:
            # eq. (5): squared error on normalized state changes (mean instead of sum)
            per = (out - y).square().mean(dim=(1, 2))
            total = per.sum()
        return total, per

    def _prepare(self, data: Any) -> tuple[Tensor, Tensor]:
        """Normalized network inputs (N, in) and targets (N, obs_dim) on the model's device."""
        d = _extract_arrays(data)
        dev = self.device
        t = {}
        for k, dim in (("obs", self.obs_dim), ("act", self.act_dim), ("next_obs", self.obs_dim)):
            v = d[k]
            v = v.detach() if isinstance(v, Tensor) else torch.as_tensor(np.asarray(v))
            if v.dim() != 2 or v.shape[1] != dim:
                raise ValueError(f"data[{k!r}] must have shape (N, {dim}), got {tuple(v.shape)}")
            t[k] = v.to(dev, torch.float32)
        n = t["obs"].shape[0]
        if not (t["act"].shape[0] == n == t["next_obs"].shape[0]):
            raise ValueError("data['obs'], data['act'] and data['next_obs'] must have the same number of rows")
        if n == 0:
            raise ValueError("data is empty")
        nz = self.normalizer
        with torch.no_grad():
            x = torch.cat([nz.normalize_obs(t["obs"]), nz.normalize_act(t["act"])], dim=-1)
            y = nz.normalize_delta(t["next_obs"] - t["obs"])
        if not (torch.isfinite(x).all() and torch.isfinite(y).all()):
            raise ValueError("data contains NaN or infinite values")
        return x, y

    @torch.no_grad()
    def _val_mse(self, x: Tensor, y: Tensor, chunk: int = 8192) -> Tensor:
        """Per-member MSE on normalized deltas of the mean prediction, (E,)."""
        e = self.ensemble_size
        total = torch.zeros(e, device=x.device)
        for i in range(0, x.shape[0], chunk):
            xs = x[i:i + chunk].unsqueeze(0).expand(e, -1, -1)
            out = self.ensemble(xs)
            mean = out[0] if self.gaussian else out
            total += (mean - y[i:i + chunk]).square().sum(dim=(1, 2))
        return total / (x.shape[0] * self.obs_dim)

    def evaluate(self, data: Any) -> list[float]:
        """Per-member MSE on normalized deltas over a whole data set (buffer or dict)."""
        x, y = self._prepare(data)
        return self._val_mse(x, y).tolist()

    def _draw_batch_indices(self, n: int, batch_size: int, gen: torch.Generator | None) -> Tensor:
        """(E, batch_size) row indices in [0, n): every member its own batch (with replacement)."""
        return torch.randint(0, n, (self.ensemble_size, batch_size), generator=gen)

    def train_steps(
        self,
        data: Any,
        num_steps: int,
        batch_size: int,
        generator: GeneratorLike = None,
        bootstrap: bool = False,
        val_fraction: float = 0.0,
        patience: int | None = None,
        eval_every: int | None = None,
        progress: bool = False,
        epochs: int | None = None,
        early_stopping: Literal["mean", "member"] = "mean",
        min_improvement: float = 0.0,
        val_max_rows: int | None = None,
    ) -> TrainResult:
        """Take ``num_steps`` Adam steps on the ensemble (or ``epochs`` passes over the data).

        Args:
            data: replay buffer (``.all()`` -> dict) or dict with arrays obs (N, obs_dim),
                act (N, act_dim), next_obs (N, obs_dim).
            num_steps: gradient steps (0 allowed).
            batch_size: rows per member per step.
            generator: torch/numpy generator or int seed of batches, split and bootstrap.
            bootstrap: if True each member trains on its own bootstrap resample of the
                training rows (drawn once per call), as in PETS; otherwise every member
                draws its own uniform batch from all training rows at every step.
            val_fraction: fraction of rows held out (same rows for all members) for the
                validation MSE; 0 disables validation.
            patience: with validation, stop after this many evaluations without a new best
                mean validation loss. With validation the weights of the best evaluation
                (step 0 included) are restored at the end, also without patience.
            eval_every: steps between evaluations (default: num_steps // 20, at least 1).
            progress: show a tqdm progress bar.
            epochs: instead of ``num_steps`` sampled batches, this many passes over the training
                rows: each pass a fresh permutation (its own per member) cut into batches of
                ``batch_size``, the last one smaller, so every row is used once per pass.
            early_stopping: with validation, ``"mean"`` judges and restores the ensemble as a
                whole (the best mean validation loss); ``"member"`` keeps each member's own best
                weights, and patience counts evaluations at which no member improved (the MBPO
                code's rule; members' shared parameters, such as learned log-variance bounds, are
                those of the last evaluation at which any member improved).
            min_improvement: an evaluation counts as an improvement only if it lowers the best
                loss by more than this fraction of it (MBPO: 0.01); 0 takes any decrease.
            val_max_rows: at most this many rows held out (MBPO: 5,000 of a 20% split).

        The normalizer is not refit here: call :meth:`update_normalizer` on the whole
        buffer first (Algorithm 1). Adam's state carries over from previous calls.
        """
        if not self.normalizer.is_fitted:
            raise RuntimeError(
                "train_steps called before update_normalizer: fit the normalization statistics "
                "from the whole buffer first (model.update_normalizer(obs, act, next_obs))"
            )
        num_steps = _check_positive_int("num_steps", num_steps, minimum=0)
        batch_size = _check_positive_int("batch_size", batch_size)
        if not (isinstance(val_fraction, float | int) and 0.0 <= val_fraction < 1.0):
            raise ValueError(f"val_fraction must be in [0, 1), got {val_fraction!r}")
        if patience is not None:
            patience = _check_positive_int("patience", patience)
            if val_fraction == 0:
                raise ValueError("patience needs a validation split: set val_fraction > 0")
        if eval_every is not None:
            eval_every = _check_positive_int("eval_every", eval_every)
        if early_stopping not in ("mean", "member"):
            raise ValueError(f"early_stopping must be 'mean' or 'member', got {early_stopping!r}")
        if not (isinstance(min_improvement, float | int) and 0.0 <= min_improvement < 1.0):
            raise ValueError(f"min_improvement must be in [0, 1), got {min_improvement!r}")
        if val_max_rows is not None:
            val_max_rows = _check_positive_int("val_max_rows", val_max_rows)
        gen = _torch_generator(generator)
        dev = self.device

        x_all, y_all = self._prepare(data)
        n_all = x_all.shape[0]
        result = TrainResult(losses=[])
        if val_fraction > 0:
            n_val = int(round(val_fraction * n_all))
            if val_max_rows is not None:
                n_val = min(n_val, val_max_rows)
            if n_val < 1 or n_all - n_val < 1:
                raise ValueError(
                    f"val_fraction={val_fraction} leaves no validation or no training rows of {n_all}"
                )
            perm = torch.randperm(n_all, generator=gen)
            val_idx, train_idx = perm[:n_val], perm[n_val:]
            result.val_indices = val_idx.numpy().copy()
            x_val, y_val = x_all[val_idx.to(dev)], y_all[val_idx.to(dev)]
            x_tr, y_tr = x_all[train_idx.to(dev)], y_all[train_idx.to(dev)]
        else:
            n_val, x_tr, y_tr = 0, x_all, y_all
        n = x_tr.shape[0]
        result.train_size, result.val_size = n, n_val
        if epochs is not None:
            epochs = _check_positive_int("epochs", epochs)
            num_steps = epochs * -(-n // batch_size)
        passes = _EpochBatches(self.ensemble_size, n, batch_size, gen) if epochs is not None else None
        boot = torch.randint(0, n, (self.ensemble_size, n), generator=gen).to(dev) if bootstrap else None

        every = eval_every or max(1, num_steps // 20)
        best_state: dict[str, Tensor] | None = None
        since_best = 0

        member_best: list[float] | None = None        # "member": each member's best loss
        member_best_steps: list[int] = []

        def improves(new: float, best: float | None) -> bool:
            return best is None or new < best * (1.0 - min_improvement)

        def evaluate(step: int) -> bool:
            """Record a validation point; True if patience ran out."""
            nonlocal best_state, since_best, member_best
            member = self._val_mse(x_val, y_val)
            mean = float(member.mean())
            result.val_steps.append(step)
            result.val_losses.append(mean)
            result.member_val_losses.append(member.tolist())
            if early_stopping == "mean":
                improved = improves(mean, result.best_val_loss)
                if improved:
                    result.best_val_loss, result.best_step = mean, step
                    best_state = copy.deepcopy(self.ensemble.state_dict())
            else:
                losses = member.tolist()
                if member_best is None:
                    member_best, member_best_steps[:] = list(losses), [step] * len(losses)
                    best_state = copy.deepcopy(self.ensemble.state_dict())
                    improved = True
                else:
                    better = [i for i, v in enumerate(losses) if improves(v, member_best[i])]
                    improved = bool(better)
                    for name, value in self.ensemble.state_dict().items():
                        if value.dim() and value.shape[0] == self.ensemble_size:   # per member
                            best_state[name][better] = value[better]
                        elif improved:                                           # shared
                            best_state[name] = value.clone()
                    for i in better:
                        member_best[i], member_best_steps[i] = losses[i], step
                result.member_best_val_losses = list(member_best)
                result.member_best_steps = list(member_best_steps)
                result.best_val_loss = float(np.mean(member_best))
                result.best_step = max(member_best_steps)
            since_best = 0 if improved else since_best + 1
            return patience is not None and since_best >= patience

        if n_val:
            evaluate(0)
        step_losses = torch.empty(num_steps, device=dev)
        self.train()
        bar = tqdm(total=num_steps, desc="dynamics model", disable=not progress, leave=False)
        taken = 0
        try:
            for step in range(num_steps):
                idx = (passes.next() if passes is not None else self._draw_batch_indices(n, batch_size, gen)).to(dev)
                if boot is not None:
                    idx = boot.gather(1, idx)                  # own bootstrap set per member
                flat = idx.reshape(-1)
                rows = idx.shape[1]
                xb = x_tr.index_select(0, flat).view(self.ensemble_size, rows, -1)
                yb = y_tr.index_select(0, flat).view(self.ensemble_size, rows, -1)
                total, per = self._member_losses(xb, yb)
                if not bool(torch.isfinite(total)):   # before the step: the weights stay finite
                    raise NumericalError(
                        f"dynamics training diverged at step {step + 1} of {num_steps}: the loss is "
                        f"{float(total.detach())} (the weights are those before this step)")
                self.optimizer.zero_grad(set_to_none=True)
                total.backward()
                self.optimizer.step()
                step_losses[step] = per.detach().mean()
                taken = step + 1
                bar.update(1)
                if progress and (taken % 50 == 0 or taken == num_steps):
                    bar.set_postfix(loss=f"{float(step_losses[step]):.4f}")
                if n_val and (taken % every == 0 or taken == num_steps):
                    if evaluate(taken):
                        result.stopped_early = taken < num_steps
                        break
        finally:
            bar.close()
            self._engine.invalidate()
        result.losses = step_losses[:taken].tolist()
        result.num_steps = taken
        restore = result.best_step != taken if early_stopping == "mean" else True
        if n_val and best_state is not None and restore:
            self.ensemble.load_state_dict(best_state)
            self._engine.invalidate()
        return result

    # ------------------------------------------------------------------ checkpoints
    def optimizer_state_dict(self) -> dict[str, Any]:
        """A snapshot (deep copy) of Adam's state (step counts and moments), to save next to
        ``state_dict()``. (``optimizer.state_dict()`` itself returns live references.)"""
        return copy.deepcopy(self.optimizer.state_dict())

    def load_optimizer_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restore Adam's state saved by :meth:`optimizer_state_dict`.

        The tensors are copied: torch's ``Optimizer.load_state_dict`` would otherwise keep
        the given tensors, and two models loaded from one in-memory dict would share moments.
        """
        self.optimizer.load_state_dict(copy.deepcopy(state_dict))

    def checkpoint(self) -> dict[str, Any]:
        """Snapshot of everything needed to resume exactly: config, model state (incl.
        normalizer), Adam state, inference dtype. Save it with ``torch.save``."""
        return {"config": dict(self.config), "model": copy.deepcopy(self.state_dict()),
                "optimizer": self.optimizer_state_dict(),
                "inference_dtype": str(self.inference_dtype).removeprefix("torch.")}

    def load_checkpoint(self, ckpt: Mapping[str, Any]) -> None:
        """Load a :meth:`checkpoint` dict into this model (same architecture)."""
        self.load_state_dict(ckpt["model"])
        self.load_optimizer_state_dict(ckpt["optimizer"])
        if "inference_dtype" in ckpt:
            self.set_inference_dtype(getattr(torch, ckpt["inference_dtype"]))

    @classmethod
    def from_checkpoint(cls, ckpt: Mapping[str, Any], device: str | torch.device = "cpu") -> DynamicsModel:
        """Build a model from a :meth:`checkpoint` dict on ``device``."""
        model = cls(**ckpt["config"], device=device)
        model.load_checkpoint(ckpt)
        return model
