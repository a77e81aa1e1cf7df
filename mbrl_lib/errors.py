"""Errors every layer may raise (the lowest layer: it imports nothing of the library)."""

from __future__ import annotations

__all__ = ["NumericalError"]


class NumericalError(RuntimeError):
    """A computation produced NaN or infinity where a number was needed.

    Raised instead of going on with garbage: by model training on a non-finite loss (the
    weights are left as they were before that step), by a planner when every candidate of an
    episode scores NaN or infinity, and by the experiment loops, which add the iteration and
    what to try. ``mbrl run`` prints the message and exits with status 3; the run folder
    keeps its last complete checkpoint.
    """
