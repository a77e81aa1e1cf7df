"""How long an MPC iteration takes on *this* machine, when the run's earlier ones ran on another.

A run outlasts sessions and moves between machines, and the machines differ: one cheetah
iteration of ``halfcheetah_mppi`` took 4,407 s on a 2-core AVX2 EPYC and 1,263 s on an AVX-512
EPYC, both at one thread. The time budget (:class:`~mbrl_lib.experiments.budget.Budget`)
estimates the next iteration from the last finished one; taken as it is from another machine,
that estimate makes a run on a slower machine overrun its budget (and lose the iteration when
the session ends) and a run on a faster one stop hours early.

So the estimate is rescaled by what both machines measured of the same work: one evaluation
step, the planning for ``num_eval_trajectories`` episodes in one call. A finished iteration
records it (``eval_seconds / eval_ep_len``: the evaluation plans for all episodes at once, and
its cost follows the episode-steps it imagines, so the ratio is the cost of a full step even
when some episodes end early); on this machine :func:`measure_eval_step_seconds` times it on a
model of the config's sizes (the values of the weights do not change the time). The factor is

    seconds here ~= seconds there * (probe here / eval step there)

and it applies to the whole iteration: planning is nearly all of an MPC iteration at the
assignments' sizes (on the cheetah, training was about 1% of one). The probe leaves the
environment's own step out, and so slightly favours this machine where the environment is a
large share of an evaluation step (small planners on cheap tasks); the budget's margin
(:data:`~mbrl_lib.experiments.budget.SAFETY`) and the fact that such runs are short keep that
harmless.

A machine is the CPU model, its family and model numbers, its vector extensions and the number
of torch threads, as each segment of ``run_info.json`` records them; the host name is not part
of it (every one of our machines calls itself ``vm``). The numbers are there because the name
is not enough: two virtual machines that both called themselves ``AMD EPYC [avx2]`` differed
3x in fp32 matmul speed (family 23 model 1 at 2.0 GHz against a later one), and a segment
recorded before the numbers were (2026-12-24) counts as another machine, so that its
iteration times are rescaled by the probe rather than trusted. Runs other than MPC (SAC, MBPO) are not rescaled.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from typing import Any

import torch

from mbrl_lib.configs import ExperimentConfig

Machine = tuple[str, tuple[str, ...], int]
"""(CPU model with its family and model numbers, its vector extensions, torch threads)."""


def cpu_name(model: str, family_model: str | None) -> str:
    """The CPU's model name with its family and model numbers where recorded (``"AMD EPYC (family 23/1)"``)."""
    return f"{model} (family {family_model})" if family_model else model


def this_machine(num_threads: int) -> Machine:
    """The machine this process runs on, with the torch threads a run would use."""
    from mbrl_lib.hardware import cpu_family_model, cpu_features, cpu_model

    return (cpu_name(cpu_model(), cpu_family_model()), tuple(cpu_features()), int(num_threads))


def segment_machine(segment: dict[str, Any]) -> Machine | None:
    """The machine a run_info segment records (None where it lacks the fields)."""
    try:
        return (cpu_name(str(segment["cpu"]), segment.get("cpu_family_model")),
                tuple(segment["cpu_features"]), int(segment["torch_threads"]))
    except (KeyError, TypeError, ValueError):
        return None


def describe(machine: Machine | None) -> str:
    if machine is None:
        return "a machine that was not recorded"
    cpu, flags, threads = machine
    return f"{cpu} [{' '.join(flags)}], {threads} thread{'s' if threads != 1 else ''}"


def iteration_segment(info: dict[str, Any], iteration: int) -> dict[str, Any] | None:
    """The run_info segment that finished ``iteration`` (the last that covers it), or None."""
    found = None
    for seg in info.get("segments") or []:
        try:
            if int(seg["start_iteration"]) <= iteration < int(seg["iterations_done"]):
                found = seg
        except (KeyError, TypeError, ValueError):
            continue
    return found


def recorded_eval_step_seconds(row: dict[str, Any]) -> float | None:
    """One evaluation step's seconds as a metrics row measured them, or None."""
    try:
        seconds, length = float(row["eval_seconds"]), float(row["eval_ep_len"])
    except (KeyError, TypeError, ValueError):
        return None
    if not (seconds > 0 and length > 0 and seconds < float("inf")):
        return None
    return seconds / length


def measure_eval_step_seconds(cfg: ExperimentConfig, rounds: int = 3) -> float:
    """Median seconds of one evaluation step's planning on this machine: one decision for
    ``max(1, cfg.num_eval_trajectories)`` episodes in one call, with the config's planner,
    ensemble, propagation and planning dtype, at ``cfg.num_threads`` threads, after one warm-up.

    The global torch random state and the thread count are left as they were, so that a run
    measured in the middle is the same run as one that was not.
    """
    from mbrl_lib.algorithms.model_fit import build_model
    from mbrl_lib.algorithms.mpc import build_mpc_policy
    from mbrl_lib.envs import get_task
    from mbrl_lib.experiments.preflight import resolve_device

    if cfg.algorithm != "mpc":
        raise ValueError(f"measure_eval_step_seconds times MPC planning; {cfg.algorithm!r} does not plan")
    threads = torch.get_num_threads()
    try:
        torch.set_num_threads(cfg.num_threads)
        with torch.random.fork_rng(devices=[]):
            task = get_task(cfg.env_id)
            device = resolve_device(cfg.device)
            model = build_model(cfg, task.obs_dim, task.act_dim, device)
            policy = build_mpc_policy(cfg, model, task, seed=0)
            obs = torch.zeros(max(1, cfg.num_eval_trajectories), task.obs_dim, device=device)
            times = []
            for i in range(rounds + 1):
                t0 = time.perf_counter()
                policy.plan(obs)
                if device.type == "cuda":
                    torch.cuda.synchronize(device)
                if i:                                   # the first call is the warm-up
                    times.append(time.perf_counter() - t0)
    finally:
        torch.set_num_threads(threads)
    return statistics.median(times)


class PlanningPace:
    """The factor that turns an iteration time measured on the machine that made it into one
    for this machine; the module docstring says how. The probe runs at most once, and only
    when a measurement from another machine is to be rescaled.

    Args:
        cfg: the run's config (only MPC configs are rescaled).
        probe: seconds of one evaluation step here (default :func:`measure_eval_step_seconds`).
    """

    def __init__(self, cfg: ExperimentConfig,
                 probe: Callable[[ExperimentConfig], float] | None = None) -> None:
        self.cfg = cfg
        self.here = this_machine(cfg.num_threads)
        self._probe = probe
        self._probed: float | None = None

    def probe_seconds(self) -> float:
        if self._probed is None:
            probe = self._probe or measure_eval_step_seconds
            self._probed = float(probe(self.cfg))
        return self._probed

    def factor(self, row: dict[str, Any], segment: dict[str, Any] | None) -> tuple[float, str]:
        """(factor, what it rests on) for an iteration time in ``row``, made by ``segment``."""
        there = None if segment is None else segment_machine(segment)
        if there == self.here:
            return 1.0, ""
        if self.cfg.algorithm != "mpc":
            return 1.0, f" (measured on {describe(there)}; runs that do not plan are not rescaled)"
        step_there = recorded_eval_step_seconds(row)
        if step_there is None:
            return 1.0, f" (measured on {describe(there)}, without an evaluation to rescale it by)"
        step_here = self.probe_seconds()
        ratio = step_here / step_there
        return ratio, (f" (measured on {describe(there)} and rescaled by {ratio:.2f}: one evaluation step "
                       f"{step_there:.3g} s there, {step_here:.3g} s on {describe(self.here)})")

    def first_iteration_seconds(self) -> float:
        """An estimate of an MPC run's iteration 0 here with nothing measured yet: its
        evaluation, full-length episodes (``ep_len`` steps) planned for all at once. The random
        data collection and the first training are left out (both small beside it on the
        cheetah, where this is a lower bound); on a task whose episodes can end early (the
        hopper, the obstacle field) the evaluation may take less."""
        if self.cfg.algorithm != "mpc" or self.cfg.num_eval_trajectories <= 0:
            return 0.0
        from mbrl_lib.envs import get_task

        steps = self.cfg.ep_len or get_task(self.cfg.env_id).episode_length
        return steps * self.probe_seconds()


__all__ = ["Machine", "PlanningPace", "cpu_name", "describe", "iteration_segment", "measure_eval_step_seconds",
           "recorded_eval_step_seconds", "segment_machine", "this_machine"]
