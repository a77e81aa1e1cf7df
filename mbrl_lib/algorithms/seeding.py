"""The random streams of a run: one per (seed, iteration, purpose), so a resumed run draws exactly
what an uninterrupted one would.

>>> stream_seed(1, 0, "collect") == stream_seed(1, 0, "collect") != stream_seed(1, 0, "eval")
True
"""

from __future__ import annotations

import numpy as np
import torch

STREAMS = {"collect": 0, "eval": 1, "model": 2, "planner": 3, "agent": 4, "init": 5, "branch": 6, "kernels": 7}
"""The purposes, each with its own stream in every iteration."""


def stream_seed(seed: int, iteration: int, purpose: str, part: int | None = None) -> int:
    """A 31-bit seed for one purpose in one iteration, derived from the run's seed; ``part``
    numbers the uses of one purpose within an iteration (MBPO's paper trains its model four
    times per epoch), each its own stream."""
    ss = np.random.SeedSequence([seed, iteration, STREAMS[purpose]] + ([] if part is None else [part]))
    return int(ss.generate_state(1)[0] & 0x7FFFFFFF)


def torch_generator(seed: int, device: torch.device) -> torch.Generator:
    gen = torch.Generator(device=device)
    gen.manual_seed(seed)
    return gen


__all__ = ["STREAMS", "stream_seed", "torch_generator"]
