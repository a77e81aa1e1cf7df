"""Typed experiment configs: one flat dataclass, read from YAML, checked before any work.

A config file names the fields it changes from the defaults below; ``base: NAME`` first loads
another config (a shipped name or a path) and then applies this file's keys on top. Command-line
overrides (``--set key=value``) are applied last. Every key is checked against the dataclass: an
unknown key, a value of the wrong type or an impossible value raises :class:`ConfigError` naming
the key and what is valid, before any environment or model is built.

Example:
    >>> cfg = load_config("obstacles_1_iter", overrides=["seed=3"])
    >>> cfg.env_id, cfg.mpc_horizon, cfg.seed
    ('mbrl_lib/Obstacles-v0', 10, 3)
"""

from __future__ import annotations

import dataclasses
import difflib
import math
import types
import typing
from dataclasses import dataclass, fields
from pathlib import Path
from typing import Any, Literal, get_args, get_origin

import yaml

from mbrl_lib.planning.registry import PLANNERS, planner_config_fields

CONFIG_DIR = Path(__file__).resolve().parent


class ConfigError(ValueError):
    """A config key or value that cannot be used; the message says which and what is valid."""


_PlannerKeys = dataclasses.make_dataclass("_PlannerKeys", planner_config_fields())
_PlannerKeys.__doc__ = """The config keys the registered planners declare (their ``Settings``)."""


@dataclass
class ExperimentConfig(_PlannerKeys):
    """Everything one run needs. Defaults follow the second assignment's MPC configuration.

    The keys of each planner (``cem_*``, ``icem_*``, ``mppi_*``) are its own section, declared
    with their types, defaults and docs beside the planner (``CEMSettings`` and the like in
    :mod:`mbrl_lib.planning`) and checked by it; in YAML and ``--set`` they are flat keys like
    every other.
    """

    # --- what to run
    name: str = "experiment"
    """Experiment name, used for the run folder and plot titles."""
    algorithm: Literal["mpc", "mbpo", "mbpo_paper"] = "mpc"
    """``mpc``: Algorithm 1 (fit the model, act with MPC, aggregate). ``mbpo``: SAC trained on real
    data plus short model rollouts (``mbpo_rollout_length`` 0 is model-free SAC), iteration by
    iteration as the second assignment runs it. ``mbpo_paper``: MBPO as its paper runs it, step by
    step (SAC updates after every real step, the model retrained every ``model_train_every``
    steps, elites, a fixed real share of each batch)."""
    env_id: str = "mbrl_lib/HalfCheetah-v0"
    """A gymnasium id; its batched reward comes from ``mbrl_lib.envs.get_task``."""
    ep_len: int | None = None
    """Episode length in steps; ``None`` keeps the environment's own (obstacles 100, reacher 200,
    cheetah 500)."""
    seed: int = 1
    """Seeds the environments, the networks, the planner and every sampler."""

    # --- data per iteration (Algorithm 1)
    num_iters: int = 1
    """Iterations of the outer loop; iteration 0 uses random data only."""
    initial_batch_size: int = 20000
    """Environment steps of uniformly random actions collected before the first model fit."""
    batch_size: int = 1000
    """Environment steps collected with the current policy in each later iteration."""
    num_eval_trajectories: int = 0
    """Evaluation episodes after each iteration (0: no evaluation); never added to the data."""
    num_envs: int = 10
    """Episodes run side by side (one vector env): MPC plans for all of them in one batch."""

    # --- dynamics model
    ensemble_size: int = 3
    """Members of the dynamics ensemble (independently initialized, own batches)."""
    num_layers: int = 2
    """Hidden layers of each member."""
    hidden_size: int = 250
    """Units per hidden layer."""
    activation: Literal["relu", "tanh", "silu", "elu"] = "relu"
    """Hidden-layer nonlinearity."""
    model_head: Literal["deterministic", "gaussian"] = "deterministic"
    """``deterministic``: MSE on normalized state changes (the assignments); ``gaussian``: mean and
    bounded log-variance trained by negative log-likelihood (PETS)."""
    learning_rate: float = 1e-3
    """Adam step size of the dynamics model (the assignment's name; SAC's is ``sac_learning_rate``)."""
    train_batch_size: int = 512
    """Transitions per member per gradient step."""
    num_agent_train_steps_per_iter: int = 1000
    """Gradient steps on the dynamics model per iteration (warm-started across iterations). The
    assignment's name says "agent"; here it trains the model, never SAC (``sac_updates_per_iter``)."""
    model_train_epochs: int | None = None
    """Train the dynamics model for this many passes over the whole buffer per iteration (each a
    fresh shuffle in batches of ``train_batch_size``, the last one smaller), as the first
    assignment does (60), instead of ``num_agent_train_steps_per_iter`` sampled batches."""
    model_bootstrap: bool = False
    """Give each member a bootstrap resample of the data instead of independent batches only."""

    # --- planning (MPC)
    mpc_strategy: str = "random"
    """Action selection, a registered planner (:data:`mbrl_lib.planning.PLANNERS`): ``random``
    shooting, ``cem`` (the cross-entropy method), ``icem`` (Pinneri et al. 2020) or ``mppi``
    (Williams et al. 2017)."""
    mpc_horizon: int = 10
    """Planning horizon H (steps imagined per candidate)."""
    mpc_num_action_sequences: int = 1000
    """Candidate action sequences K per planning step."""
    # the planners' own keys (cem_*, icem_*, mppi_*) are declared by the planners themselves
    # (each planner's Settings, mbrl_lib.planning) and come in through _PlannerKeys
    propagation: Literal["expectation", "ts1", "tsinf"] = "expectation"
    """How imagined states move through the ensemble: every member rolls its own trajectory and
    returns are averaged (``expectation``), or PETS trajectory sampling TS1 / TS-inf."""
    num_particles: int = 1
    """Particles per candidate for TS1 / TS-inf."""
    mpc_warm_start: bool = False
    """Start each plan from the previous step's plan shifted by one step."""
    planning_dtype: Literal["float32", "bfloat16", "int8", "auto"] = "float32"
    """Precision of the model forwards inside planning: float32; bfloat16 (fast only with AMX
    or AVX512-BF16); int8 (CPU: int8 weights and dynamically quantized activations in the
    hidden layers, an approximation of about 2% of the predicted change); auto (the fastest
    of these on this machine for the run's own planning call, timed once when the run's model
    is first built and kept on resume: :mod:`mbrl_lib.algorithms.planning_kernels`; recorded in
    run_info.json under ``planning.kernels``). The training of the model is always float32."""
    planning_kernels: Literal["rule", "auto"] = "rule"
    """Which float32 kernels plan: ``rule`` (:func:`mbrl_lib.hardware.cpu_gemm_backend`: oneDNN
    on AMD CPUs with AVX2, else bmm) or ``auto`` (time the run's own planning call once with
    the plain reference path, bmm and oneDNN -- and int8 and bf16 if ``planning_dtype`` is
    ``auto`` -- and keep the fastest for the whole run; ``MBRL_CPU_GEMM`` still fixes the
    kernels). ``rule`` is the default while the campaigns started under it run."""
    allow_slow_bfloat16: bool = False
    """Run ``planning_dtype: bfloat16`` also on a CPU without AMX or AVX512-BF16, where bf16
    matmuls are emulated and planning is many times slower (otherwise such a run is refused)."""

    # --- SAC and MBPO (algorithm: mbpo)
    sac_hidden_size: int = 256
    """Units per hidden layer of the SAC actor and critics."""
    sac_num_layers: int = 2
    """Hidden layers of the SAC actor and critics."""
    sac_learning_rate: float = 3e-4
    """Adam step size of the actor, the critics and the temperature."""
    sac_num_critics: int = 2
    """Critic networks, each with its own target network."""
    sac_backup: Literal["min", "mean"] = "min"
    """Target over the critics: minimum (clipped double Q) or mean."""
    sac_discount: float = 0.99
    """Discount factor gamma."""
    sac_tau: float = 0.005
    """Soft target update rate."""
    sac_temperature: float = 0.05
    """Entropy temperature alpha (the starting value when it is learned)."""
    sac_learn_temperature: bool = False
    """Tune alpha toward the target entropy -|A| instead of keeping it fixed."""
    sac_batch_size: int = 1500
    """Transitions per SAC update."""
    sac_updates_per_iter: int = 5000
    """SAC gradient updates per iteration."""
    mbpo_rollout_length: int = 0
    """k: steps of each model rollout branched from real states (0 SAC, 1 Dyna-style, 10 MBPO)."""
    mbpo_rollouts_per_update: int = 1
    """Model rollouts branched per SAC update; branched in batches, not one at a time."""
    mbpo_real_ratio: float | None = None
    """Share of each SAC batch drawn from real data, the rest from model data (MBPO's paper uses
    0.05). ``null`` samples uniformly from the union of real and model data, as the assignment's
    single agent replay buffer does."""
    mbpo_model_buffer_size: int = 1_000_000
    """Model transitions kept (oldest dropped first)."""
    mbpo_rollout_member: Literal["mean", "random"] = "mean"
    """Which prediction a model rollout follows: the ensemble's mean (the second assignment's
    reference code) or a random member per rollout and step (MBPO's paper)."""
    mbpo_rollout_chunk: int = 1
    """SAC updates whose model rollouts are branched together, before the first of them: 1 is
    the reference's order (before every update, its rollouts from start states of that moment,
    with the actor of that moment); a larger chunk branches ``chunk x mbpo_rollouts_per_update``
    rollouts at once with the actor at the chunk's start (faster, not the reference)."""

    # --- MBPO as its paper runs it (algorithm: mbpo_paper): an iteration is an epoch of
    # batch_size real steps, one at a time
    sac_target_entropy: float | None = None
    """Target entropy of a learned temperature, in nats; ``null`` is -|A| (MBPO's HalfCheetah: -3)."""
    sac_linear_kernels: Literal["torch", "onednn"] = "torch"
    """The matmuls of SAC's networks, forward and backward: PyTorch's own, or oneDNN's linear
    (:mod:`mbrl_lib.agents.onednn_linear`, CPU only; 1.2-1.3x faster per update on the Zen 5 EPYC,
    benchmarks/bench_sac.py). The same function to float32 rounding."""
    sac_fused_adam: bool = False
    """Step SAC's optimizers with PyTorch's fused Adam kernel (the same rule, faster on small
    networks: benchmarks/bench_sac.py; rounding differs in the last bits from the default)."""
    sac_updates_per_step: int = 40
    """mbpo_paper: SAC updates after every real environment step (MBPO: 40; SAC alone: 1)."""
    model_train_every: int = 250
    """mbpo_paper: real steps between two trainings of the model, each followed by a batch of
    ``mbpo_rollouts_per_train`` model rollouts."""
    model_holdout_fraction: float = 0.2
    """mbpo_paper: share of the real data held out to early-stop the model and choose its elites."""
    model_holdout_max: int = 5000
    """mbpo_paper: at most this many rows held out."""
    model_patience: int = 5
    """mbpo_paper: the model stops training after this many epochs in which no member's held-out
    loss improved by more than ``model_min_improvement``; each member keeps its best weights."""
    model_min_improvement: float = 0.01
    """mbpo_paper: the relative decrease of a held-out loss that counts as an improvement."""
    model_max_epochs: int = 200
    """mbpo_paper: passes over the real data at most per training (a bound the early stop
    should never reach; MBPO's code has a time bound instead)."""
    model_num_elites: int | None = None
    """mbpo_paper: members rollouts draw from, the best by held-out loss (MBPO: 5 of 7); ``null``: all."""
    mbpo_rollouts_per_train: int = 100_000
    """mbpo_paper: model rollouts branched from real states after each training of the model."""
    mbpo_rollout_length_max: int | None = None
    """mbpo_paper: with ``mbpo_rollout_ramp``, the rollout length grows linearly from
    ``mbpo_rollout_length`` to this between those epochs (MBPO's schedule); ``null``: constant."""
    mbpo_rollout_ramp_start: int = 0
    """mbpo_paper: the epoch (iteration) the rollout length starts to grow at."""
    mbpo_rollout_ramp_end: int = 1
    """mbpo_paper: the epoch it reaches ``mbpo_rollout_length_max`` at."""
    mbpo_model_retain_epochs: int = 1
    """mbpo_paper: the model buffer holds the rollouts of this many epochs (MBPO: 1)."""

    # --- machinery
    device: str = "cpu"
    """Torch device: ``cpu``, ``cuda``, ``cuda:N`` or ``auto`` (CUDA when available)."""
    num_threads: int = 2
    """Torch CPU threads; on a 2-core machine never run two runs at 2 threads side by side."""
    progress: bool = True
    """Show tqdm progress bars."""

    def validate(self) -> ExperimentConfig:
        """Check values that types alone cannot; raise :class:`ConfigError` naming the key."""
        positive = [
            "num_iters", "num_envs", "ensemble_size", "hidden_size", "train_batch_size",
            "mpc_horizon", "mpc_num_action_sequences", "num_particles", "sac_hidden_size", "sac_num_layers", "sac_num_critics",
            "sac_batch_size", "num_threads", "mbpo_rollouts_per_update", "mbpo_model_buffer_size",
            "mbpo_rollout_chunk", "sac_updates_per_step", "model_train_every", "model_holdout_max",
            "model_patience", "model_max_epochs", "mbpo_rollouts_per_train", "mbpo_model_retain_epochs",
        ]
        for key in positive:
            if getattr(self, key) < 1:
                raise ConfigError(f"{key} must be >= 1, got {getattr(self, key)}")
        non_negative = [
            "initial_batch_size", "batch_size", "num_eval_trajectories", "num_layers",
            "num_agent_train_steps_per_iter", "sac_updates_per_iter", "mbpo_rollout_length",
        ]
        for key in non_negative:
            if getattr(self, key) < 0:
                raise ConfigError(f"{key} must be >= 0, got {getattr(self, key)}")
        if self.model_train_epochs is not None and self.model_train_epochs < 1:
            raise ConfigError(f"model_train_epochs must be >= 1 or null, got {self.model_train_epochs}")
        if self.ep_len is not None and self.ep_len < 1:
            raise ConfigError(f"ep_len must be >= 1 or null, got {self.ep_len}")
        if self.initial_batch_size < 1:
            raise ConfigError("initial_batch_size must be >= 1: the first model fit needs data")
        if self.mpc_strategy not in PLANNERS:
            raise ConfigError(f"mpc_strategy must be one of {', '.join(repr(p) for p in PLANNERS)}, "
                              f"got {self.mpc_strategy!r}")
        for planner in PLANNERS.values():       # every planner's keys, whichever plans this run
            try:
                planner.check_config(self)
            except ValueError as err:
                raise ConfigError(str(err)) from None
        if not 0.0 < self.model_holdout_fraction < 1.0:
            raise ConfigError(f"model_holdout_fraction must be in (0, 1), got {self.model_holdout_fraction}")
        if not 0.0 <= self.model_min_improvement < 1.0:
            raise ConfigError(f"model_min_improvement must be in [0, 1), got {self.model_min_improvement}")
        if self.model_num_elites is not None and not 1 <= self.model_num_elites <= self.ensemble_size:
            raise ConfigError(f"model_num_elites must be in [1, ensemble_size={self.ensemble_size}] or null, "
                              f"got {self.model_num_elites}")
        if self.mbpo_rollout_length_max is not None:
            if self.mbpo_rollout_length_max < self.mbpo_rollout_length:
                raise ConfigError(f"mbpo_rollout_length_max ({self.mbpo_rollout_length_max}) must be >= "
                                  f"mbpo_rollout_length ({self.mbpo_rollout_length})")
            if self.mbpo_rollout_ramp_end <= self.mbpo_rollout_ramp_start:
                raise ConfigError(f"mbpo_rollout_ramp_end ({self.mbpo_rollout_ramp_end}) must be after "
                                  f"mbpo_rollout_ramp_start ({self.mbpo_rollout_ramp_start})")
        if self.algorithm == "mbpo_paper" and self.mbpo_real_ratio is None:
            raise ConfigError("algorithm mbpo_paper draws a fixed share of real data into every SAC batch: "
                              "set mbpo_real_ratio (MBPO: 0.05)")
        if self.algorithm == "mbpo_paper" and self.batch_size % self.model_train_every:
            raise ConfigError(f"batch_size ({self.batch_size}, the real steps of an epoch) must be a multiple of "
                              f"model_train_every ({self.model_train_every}) for algorithm mbpo_paper")
        if self.mbpo_real_ratio is not None and not 0.0 <= self.mbpo_real_ratio <= 1.0:
            raise ConfigError(f"mbpo_real_ratio must be in [0, 1], got {self.mbpo_real_ratio}")
        if not 0.0 < self.sac_discount < 1.0:
            raise ConfigError(f"sac_discount must be in (0, 1), got {self.sac_discount}")
        if not 0.0 < self.sac_tau <= 1.0:
            raise ConfigError(f"sac_tau must be in (0, 1], got {self.sac_tau}")
        for key in ("learning_rate", "sac_learning_rate"):
            if getattr(self, key) <= 0:
                raise ConfigError(f"{key} must be > 0, got {getattr(self, key)}")
        if self.sac_temperature < 0:
            raise ConfigError(f"sac_temperature must be >= 0, got {self.sac_temperature}")
        if self.propagation != "expectation" and self.model_head != "gaussian":
            raise ConfigError(
                f"propagation={self.propagation!r} samples the model: it needs model_head: gaussian"
            )
        if not (self.device in ("cpu", "cuda", "auto") or self.device.startswith("cuda:")):
            raise ConfigError(f"device must be cpu, cuda, cuda:N or auto, got {self.device!r}")
        return self

    def to_dict(self) -> dict[str, Any]:
        """Every key and value, the planners' keys after ``mpc_num_action_sequences`` (the order a
        saved config.yaml lists them in)."""
        values = dataclasses.asdict(self)
        planner_keys = [f.name for f in fields(_PlannerKeys)]
        out: dict[str, Any] = {}
        for key, value in values.items():
            if key in planner_keys:
                continue
            out[key] = value
            if key == "mpc_num_action_sequences":
                out.update((k, values[k]) for k in planner_keys)
        return out


FIELD_TYPES = {f.name: f.type for f in fields(ExperimentConfig)}
_HINTS = typing.get_type_hints(ExperimentConfig)


def shipped_configs() -> list[str]:
    """Names of the configs shipped in ``mbrl_lib/configs``."""
    return sorted(p.stem for p in CONFIG_DIR.glob("*.yaml"))


def _coerce(key: str, value: Any) -> Any:
    """Check ``value`` against the annotation of field ``key``; return it in the field's type."""
    hint = _HINTS[key]
    options = get_args(hint) if get_origin(hint) in (typing.Union, types.UnionType) else (hint,)
    errors = []
    for option in options:
        if option is type(None):
            if value is None:
                return None
            errors.append("null")
            continue
        if get_origin(option) is Literal:
            if value in get_args(option):
                return value
            errors.append(" | ".join(repr(c) for c in get_args(option)))
            continue
        if option in (int, float) and isinstance(value, str):
            value = _number_from_text(value)      # "1e-4": YAML 1.1 reads it as a string
        if option in (int, float) and isinstance(value, float) and not math.isfinite(value):
            raise ConfigError(f"{key} must be a finite number, got {value!r}")
        if option is bool:
            if isinstance(value, bool):
                return value
        elif option is int:
            if isinstance(value, int) and not isinstance(value, bool):
                return value
            if isinstance(value, float) and value.is_integer():
                return int(value)  # 5e3 in YAML
        elif option is float:
            if isinstance(value, (int, float)) and not isinstance(value, bool):
                return float(value)
        elif option is str:
            if isinstance(value, str):
                return value
        errors.append(option.__name__)
    raise ConfigError(f"{key} must be {' or '.join(errors)}, got {value!r} ({type(value).__name__})")


def _number_from_text(text: str) -> Any:
    """Every float spelling Python accepts (``1e-4``, ``5E3``, ``1.0e6``), else ``text``."""
    try:
        return float(text.strip().replace("_", ""))
    except ValueError:
        return text


def _unknown_key_message(key: str) -> str:
    close = difflib.get_close_matches(key, FIELD_TYPES, n=3)
    hint = f" Did you mean {', '.join(close)}?" if close else ""
    return f"unknown config key {key!r}.{hint} Valid keys: {', '.join(FIELD_TYPES)}"


def _resolve_path(name_or_path: str | Path) -> Path:
    path = Path(name_or_path)
    if path.suffix in (".yaml", ".yml") or path.exists():
        if not path.exists():
            raise ConfigError(f"config file {path} does not exist")
        return path
    shipped = CONFIG_DIR / f"{name_or_path}.yaml"
    if not shipped.exists():
        raise ConfigError(
            f"no config named {name_or_path!r}: give a YAML path or one of {', '.join(shipped_configs())}"
        )
    return shipped


def _load_raw(name_or_path: str | Path, seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    path = _resolve_path(name_or_path)
    if path.resolve() in seen:
        raise ConfigError(f"config {path} includes itself through 'base'")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as err:
        raise ConfigError(f"config {path} is not valid YAML: {err}") from err
    if not isinstance(data, dict):
        raise ConfigError(f"config {path} must be a mapping of keys to values")
    base = data.pop("base", None)
    if base and Path(str(base)).suffix in (".yaml", ".yml") and not Path(str(base)).is_absolute():
        base = path.parent / str(base)            # a relative base is relative to this file
    merged = _load_raw(base, seen + (path.resolve(),)) if base else {}
    for key in data:
        if key not in FIELD_TYPES:
            raise ConfigError(f"{path.name}: {_unknown_key_message(key)}")
    merged.update(data)
    return merged


def parse_override(text: str) -> tuple[str, Any]:
    """``"key=value"`` -> (key, value), the value read as YAML (``3``, ``0.01``, ``true``, ``cem``)."""
    if "=" not in text:
        raise ConfigError(f"override {text!r} must look like key=value")
    key, raw = text.split("=", 1)
    key = key.strip()
    if key not in FIELD_TYPES:
        raise ConfigError(_unknown_key_message(key))
    return key, yaml.safe_load(raw) if raw.strip() else None


def make_config(values: dict[str, Any]) -> ExperimentConfig:
    """Build and validate a config from a dict of field values."""
    for key in values:
        if key not in FIELD_TYPES:
            raise ConfigError(_unknown_key_message(key))
    typed = {key: _coerce(key, value) for key, value in values.items()}
    return ExperimentConfig(**typed).validate()


def load_config(
    name_or_path: str | Path, overrides: list[str] | None = None, seed: int | None = None
) -> ExperimentConfig:
    """Load a shipped config (by name) or a YAML file, apply ``key=value`` overrides and a seed."""
    values = _load_raw(name_or_path)
    for text in overrides or []:
        key, value = parse_override(text)
        values[key] = value
    if seed is not None:
        values["seed"] = seed
    return make_config(values)


def save_config(cfg: ExperimentConfig, path: str | Path) -> None:
    """Write the fully resolved config (every field) as YAML."""
    Path(path).write_text(yaml.safe_dump(cfg.to_dict(), sort_keys=False))
