"""Imagined rollouts of candidate action sequences through a dynamics-model ensemble.

This is the hot path of model-predictive control: every candidate sequence of every
parallel episode is rolled through every ensemble member in ONE batched tensor program
per time step (one ``model.predict_members`` call on a state tensor
(E, P*K*particles, obs_dim), one batched reward call). Nothing in the time loop touches
numpy or loops over members or candidates in Python. Very large batches are cut into a
few blocks of whole candidates (``chunk_size``), each run over the whole horizon with one
call per step: the same arithmetic, but a block's activations stay in the CPU caches.

Shapes used throughout
----------------------
``P`` parallel episodes (start states), ``K`` candidate action sequences per episode,
``H`` horizon, ``E`` ensemble members, ``obs_dim`` / ``act_dim`` the task's sizes.

Termination convention
----------------------
A trajectory's return is ``sum_t discount**t * r_t * alive_t``, where ``alive_t`` is 1
until (and including) the first step ``t`` at which ``task.terminated`` is true and 0
afterwards. The terminating step's reward therefore counts, exactly as gymnasium's
``env.step`` returns the reward of the transition that ends the episode together with
``terminated=True``; rewards of steps imagined after that are dropped. States keep being
propagated after termination (the batch stays rectangular), only their rewards are masked.
"""

from __future__ import annotations

from typing import Any, Literal, Protocol, runtime_checkable

import torch
from torch import Tensor

__all__ = [
    "CPU_CHUNK_SIZE",
    "PROPAGATIONS",
    "EnsembleModel",
    "ImaginedReturn",
    "RewardTask",
    "imagine_returns",
]

Propagation = Literal["expectation", "ts1", "tsinf"]
PROPAGATIONS: tuple[str, ...] = ("expectation", "ts1", "tsinf")
#: Rollouts per member per model call that ``chunk_size="auto"`` uses on CPUs (measured
#: with benchmarks/bench_planning.py on the project's 2-core Xeon); accelerators get one call.
CPU_CHUNK_SIZE: int = 2048
ChunkSize = int | None | Literal["auto"]


@runtime_checkable
class EnsembleModel(Protocol):
    """What imagination needs of a dynamics model (``mbrl_lib.models.DynamicsModel`` has it)."""

    ensemble_size: int
    obs_dim: int
    act_dim: int

    def predict_members(
        self, obs: Tensor, act: Tensor, sample: bool = False, generator: Any = None
    ) -> Tensor:
        """obs (E, *B, obs_dim), act (E, *B, act_dim) -> next obs (E, *B, obs_dim)."""
        ...


@runtime_checkable
class RewardTask(Protocol):
    """What imagination needs of a task (``mbrl_lib.envs.TaskFunctions`` has it). A task may
    also have ``plan_reward`` (the same signature as ``reward``), which is then scored instead."""

    def reward(self, obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
        """Batched over any leading shape: (*B, obs_dim), (*B, act_dim), (*B, obs_dim) -> (*B,)."""
        ...

    def terminated(self, obs: Tensor, act: Tensor, next_obs: Tensor) -> Tensor:
        """Same shapes as ``reward``; a bool tensor (*B,)."""
        ...


def _accumulation_dtype(dtype: torch.dtype) -> torch.dtype:
    """Returns are summed in at least fp32, also when the model runs in bf16/fp16."""
    return torch.promote_types(dtype, torch.float32)


def _check_inputs(
    model: EnsembleModel,
    start_obs: Tensor,
    actions: Tensor,
    propagation: str,
    num_particles: int,
    discount: float,
    chunk_size: ChunkSize,
) -> None:
    if not isinstance(start_obs, Tensor):
        raise TypeError(f"start_obs must be a torch.Tensor of shape (P, obs_dim), got {type(start_obs).__name__}")
    if not isinstance(actions, Tensor):
        raise TypeError(
            f"actions must be a torch.Tensor of shape (P, K, H, act_dim), got {type(actions).__name__}"
        )
    obs_dim = int(model.obs_dim)
    act_dim = int(model.act_dim)
    if start_obs.dim() != 2 or start_obs.shape[1] != obs_dim:
        raise ValueError(
            f"start_obs must have shape (P, obs_dim={obs_dim}), got {tuple(start_obs.shape)}"
        )
    if actions.dim() != 4 or actions.shape[-1] != act_dim:
        raise ValueError(
            f"actions must have shape (P, K, H, act_dim={act_dim}), got {tuple(actions.shape)}"
        )
    if actions.shape[0] != start_obs.shape[0]:
        raise ValueError(
            f"actions has {actions.shape[0]} episodes (dim 0) but start_obs has {start_obs.shape[0]}"
        )
    if min(actions.shape[:3]) < 1:
        raise ValueError(f"actions must have P, K, H >= 1, got shape {tuple(actions.shape)}")
    if propagation not in PROPAGATIONS:
        raise ValueError(f"propagation must be one of {PROPAGATIONS}, got {propagation!r}")
    if isinstance(num_particles, bool) or not isinstance(num_particles, int) or num_particles < 1:
        raise ValueError(f"num_particles must be an int >= 1, got {num_particles!r}")
    if not 0.0 <= float(discount) <= 1.0:
        raise ValueError(f"discount must be in [0, 1], got {discount!r}")
    if chunk_size is not None and chunk_size != "auto" and (
        isinstance(chunk_size, bool) or not isinstance(chunk_size, int) or chunk_size < 1
    ):
        raise ValueError(f"chunk_size must be an int >= 1, None or 'auto', got {chunk_size!r}")


def imagine_returns(
    model: EnsembleModel,
    task: RewardTask,
    start_obs: Tensor,
    actions: Tensor,
    propagation: Propagation = "expectation",
    num_particles: int = 1,
    generator: torch.Generator | None = None,
    discount: float = 1.0,
    sample: bool | None = None,
    chunk_size: ChunkSize = "auto",
) -> Tensor:
    """Imagined (discounted) return of every candidate action sequence.

    Args:
        model: ensemble dynamics model with ``predict_members(obs (E, N, obs_dim),
            act (E, N, act_dim), sample, generator) -> (E, N, obs_dim)``.
        task: batched torch ``reward(obs, act, next_obs)`` and ``terminated(...)``.
        start_obs: (P, obs_dim) current state of each of P parallel episodes.
        actions: (P, K, H, act_dim) K candidate sequences of H actions per episode.
        propagation: how trajectories are assigned to ensemble members.

            * ``"expectation"``: every member rolls out every candidate on its own
              (state tensor (E, P*K*num_particles, obs_dim)); the return is the mean over
              members (and particles). With a deterministic ensemble this is the
              assignment's "N independent rollouts per candidate, rewards averaged".
            * ``"ts1"`` (PETS trajectory sampling, Chua et al. 2018): ``num_particles``
              particles per candidate; at every step each particle is handed to a member
              drawn afresh. Implemented as a random permutation of the particles of each
              candidate over the E member slots per step (so each member gets exactly
              num_particles/E of them and the step stays one batched call), which draws
              every particle's member uniformly at random.
            * ``"tsinf"``: like ts1, but each particle keeps its member for the whole
              horizon.
        num_particles: particles per candidate. For ts1/tsinf it must be a positive
            multiple of the ensemble size. For "expectation" it multiplies the rollouts per
            member and is only useful with ``sample=True``.
        generator: torch.Generator on the model's device for ts1 permutations and Gaussian
            sampling (None: torch's global generator).
        discount: per-step discount ``gamma``; the step-t reward is weighted ``gamma**t``.
        sample: draw next states from a Gaussian model's predicted distribution. Default:
            False for "expectation" (members' means), True for "ts1"/"tsinf" (PETS).
        chunk_size: most rollouts per member in one model call. Larger batches are split
            into blocks of whole candidates, each rolled over the whole horizon (one
            batched call per step per block): on CPUs the activations of a block then stay
            in cache, which is faster than one huge call (see benchmarks/bench_planning.py).
            None: all P*K*num_particles rollouts at once; "auto": on a CPU the model's
            ``preferred_cpu_rows_per_call`` where it has one, else ``CPU_CHUNK_SIZE``; None on
            other devices. Deterministic predictions do not depend on it; the random streams
            of sampled ones (Gaussian noise, ts1's member draws) do, being drawn per block.

    Returns:
        (P, K) mean imagined return, in at least fp32 whatever dtype the model runs in.
        See the module docstring for the termination convention.
    """
    _check_inputs(model, start_obs, actions, propagation, num_particles, discount, chunk_size)
    if sample is None:
        sample = propagation != "expectation"
    if propagation == "expectation" and num_particles > 1 and not sample:
        raise ValueError(
            f"num_particles={num_particles} with propagation='expectation' and sample=False "
            "would repeat identical rollouts; use num_particles=1 or sample=True"
        )
    E = int(model.ensemble_size)
    if propagation != "expectation" and num_particles % E != 0:
        raise ValueError(
            f"num_particles must be a multiple of the ensemble size {E} for "
            f"propagation={propagation!r}, got {num_particles}"
        )
    P, K, H, A = actions.shape
    G = num_particles if propagation == "expectation" else num_particles // E
    # Every candidate starts in its episode's state (Algorithm 2: s_0^j = s for all j).
    starts = start_obs.repeat_interleave(K, dim=0)  # (P*K, obs_dim), candidate c = p*K + k
    seqs = actions.reshape(P * K, H, A)
    if chunk_size == "auto":
        chunk_size = _auto_chunk_size(model, start_obs.device)
    if chunk_size is None or P * K * G <= chunk_size:
        out = _rollout_block(model, task, starts, seqs, E, G, propagation, sample, generator, discount)
    else:
        per_block = max(1, chunk_size // G)
        out = torch.cat([
            _rollout_block(model, task, starts[i : i + per_block], seqs[i : i + per_block], E, G,
                           propagation, sample, generator, discount)
            for i in range(0, P * K, per_block)
        ])
    return out.reshape(P, K)


def _auto_chunk_size(model: EnsembleModel, device: torch.device) -> int | None:
    """``chunk_size="auto"``: one call on accelerators; on CPUs the model's preference where it
    states one (``preferred_cpu_rows_per_call``, e.g. the oneDNN kernels with freed memory kept),
    else :data:`CPU_CHUNK_SIZE`."""
    if device.type != "cpu":
        return None
    return getattr(model, "preferred_cpu_rows_per_call", None) or CPU_CHUNK_SIZE


def _rollout_block(
    model: EnsembleModel,
    task: RewardTask,
    starts: Tensor,
    seqs: Tensor,
    E: int,
    G: int,
    propagation: str,
    sample: bool,
    generator: torch.Generator | None,
    discount: float,
) -> Tensor:
    """Mean return of C candidates: starts (C, obs_dim), seqs (C, H, A) -> (C,).

    The whole horizon runs for this block of candidates, one ``predict_members`` call per
    step for all E members and C*G rollouts per member.
    """
    C, H, A = seqs.shape
    N = C * G  # rollouts per member
    obs_dim = starts.shape[1]
    # State layout: (E, C, G, obs_dim) flattened to (E, N, obs_dim); the rollout of member
    # e, candidate c, particle g sits at row c*G + g of member e.
    state = starts.reshape(1, C, 1, obs_dim).expand(E, C, G, obs_dim).reshape(E, N, obs_dim)
    # Actions per step, laid out like the state once, before the loop: (H, N, A). They
    # depend on the candidate only, so the member axis is a free broadcast (expand).
    act_steps = seqs.permute(1, 0, 2).reshape(H, C, 1, A)
    if G > 1:
        act_steps = act_steps.expand(H, C, G, A)
    act_steps = act_steps.reshape(H, N, A)
    if act_steps.dtype != state.dtype:
        act_steps = act_steps.to(state.dtype)

    acc_dtype = _accumulation_dtype(state.dtype)
    # what the planner maximizes: the task's planning objective where it has one of its own
    # (TaskFunctions.planning_reward), its reward otherwise
    score = getattr(task, "plan_reward", task.reward)
    returns = torch.zeros(E * N, dtype=acc_dtype, device=state.device)
    alive = torch.ones(E * N, dtype=torch.bool, device=state.device)

    ts1 = propagation == "ts1" and E > 1
    if ts1:
        M = E * G  # particles per candidate
        # Flat row (in the E*N layout) of particle slot j = e*G + g of candidate c.
        slot = torch.arange(M, device=state.device)
        slot_row = (slot // G) * N + slot % G  # (M,)
        cand_row = torch.arange(C, device=state.device).unsqueeze(1) * G  # (C, 1)
        slot_rows = slot_row.unsqueeze(0) + cand_row  # (C, M)
        flat_slot_rows = slot_rows.reshape(-1)
        keys = torch.empty(C, M, device=state.device)
        source = torch.empty(E * N, dtype=torch.long, device=state.device)

    for t in range(H):
        act_t = act_steps[t].unsqueeze(0).expand(E, N, A)
        if ts1 and t > 0:
            # TS1: re-draw every particle's member. A uniformly random permutation of the
            # M particle slots of each candidate (over the E member blocks) moves the
            # particle in slot perm[c, j] to slot j; its state, running return and alive
            # flag travel with it, so member e now propagates different particles.
            keys.uniform_(generator=generator)
            perm = keys.argsort(dim=1)  # (C, M)
            source[flat_slot_rows] = slot_rows.gather(1, perm).reshape(-1)
            state = state.reshape(E * N, obs_dim).index_select(0, source).reshape(E, N, obs_dim)
            returns = returns.index_select(0, source)
            alive = alive.index_select(0, source)
        next_state = model.predict_members(state, act_t, sample=sample, generator=generator)
        if next_state.shape != state.shape:
            raise RuntimeError(
                f"model.predict_members returned shape {tuple(next_state.shape)}, "
                f"expected {tuple(state.shape)}"
            )
        # Score in the accumulation dtype (reward functions of low-precision states lose
        # too much), then r_t * alive_t * gamma**t (module docstring).
        if next_state.dtype != acc_dtype:
            s_r, a_r, n_r = state.to(acc_dtype), act_t.to(acc_dtype), next_state.to(acc_dtype)
        else:
            s_r, a_r, n_r = state, act_t, next_state
        rew = score(s_r, a_r, n_r).reshape(E * N)
        # where, not a multiplication by the mask: a trajectory that diverged after its
        # termination (inf/NaN reward) must not poison the return.
        returns.add_(torch.where(alive, rew, 0.0), alpha=discount**t)
        done = task.terminated(s_r, a_r, n_r).reshape(E * N)
        if done.dtype != torch.bool:
            done = done != 0
        alive.logical_and_(~done)
        state = next_state

    # Mean over members and particles: (E, C, G) -> (C,).
    return returns.reshape(E, C, G).mean(dim=(0, 2))


class ImaginedReturn:
    """A planner objective: ``objective(start_obs (P, obs_dim), actions (P, K, H, A)) -> (P, K)``.

    Binds a model, a task and the propagation settings of :func:`imagine_returns`.
    """

    def __init__(
        self,
        model: EnsembleModel,
        task: RewardTask,
        propagation: Propagation = "expectation",
        num_particles: int = 1,
        discount: float = 1.0,
        generator: torch.Generator | None = None,
        sample: bool | None = None,
        chunk_size: ChunkSize = "auto",
    ) -> None:
        if propagation not in PROPAGATIONS:
            raise ValueError(f"propagation must be one of {PROPAGATIONS}, got {propagation!r}")
        self.model = model
        self.task = task
        self.propagation: Propagation = propagation
        self.num_particles = num_particles
        self.discount = discount
        self.generator = generator
        self.sample = sample
        self.chunk_size = chunk_size

    def __call__(self, start_obs: Tensor, actions: Tensor) -> Tensor:
        return imagine_returns(
            self.model,
            self.task,
            start_obs,
            actions,
            propagation=self.propagation,
            num_particles=self.num_particles,
            generator=self.generator,
            discount=self.discount,
            sample=self.sample,
            chunk_size=self.chunk_size,
        )
