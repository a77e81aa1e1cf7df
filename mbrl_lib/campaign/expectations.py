"""What the assignments say each experiment should reach, as data: the report's verdicts are
computed against these, never typed in."""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Expectation:
    """What an assignment says a run should reach."""

    text: str
    """The expectation as the assignment words it."""
    metric: str
    """``eval_return`` (the final iteration's) or ``loss_at_500`` (training loss at step 500)."""
    threshold: float
    """The run meets the expectation when the metric is on the right side of this."""
    higher_is_better: bool = True
    upper: float | None = None
    """For an expected range ("about 250 to 350"): its other end. A run beyond it is reported as
    beyond the range, not as meeting it (the assignment's number is then not reproduced, even
    when ours is better)."""
    caveat: str = ""
    """Why our number cannot be set beside the assignment's (then the verdict says so)."""


EXPECTED = {
    "halfcheetah_0_iter": Expectation("loss < 0.2 by step 500", "loss_at_500", 0.2, higher_is_better=False),
    "obstacles_1_iter": Expectation("eval return > -70", "eval_return", -70.0),
    "obstacles_multi_iter": Expectation("about -25 to -20", "eval_return", -25.0, upper=-20.0),
    "reacher_multi_iter": Expectation("about -300 to -250", "eval_return", -300.0, upper=-250.0),
    "halfcheetah_multi_iter": Expectation("about 250 to 350", "eval_return", 250.0, upper=350.0),
    "halfcheetah_cem": Expectation("about 800 or more", "eval_return", 800.0),
    "halfcheetah_mbpo": Expectation("about 700 or more at rollout length 10", "eval_return", 700.0),
}
"""Keyed by experiment folder name; the MBPO expectation applies to rollout length 10 only."""


def expectation_for(experiment: str, cfg: dict) -> Expectation | None:
    if cfg.get("algorithm") == "mbpo":
        return EXPECTED["halfcheetah_mbpo"] if cfg.get("mbpo_rollout_length") == 10 else None
    if experiment.startswith("halfcheetah_cem-cem_num_iters-"):
        # "around 800 or higher when using CEM on the cheetah env. Try a cem_num_iters value of
        # both 2 and 4": the expectation covers both settings
        return EXPECTED["halfcheetah_cem"]
    return EXPECTED.get(experiment)


ASKED_WITHOUT_A_NUMBER = {
    "halfcheetah_2017_random": "report the returns (no number given)",
    "halfcheetah_2017_onpolicy": "graph the average return per iteration (no number given)",
}
"""What the first assignment asks of its two experiments, which name no number to reach (their
verdict is "(no target)")."""


__all__ = ["ASKED_WITHOUT_A_NUMBER", "EXPECTED", "Expectation", "expectation_for"]
