"""Stopping a run on SIGTERM or SIGINT without losing or damaging anything.

Schedulers (Slurm, Kubernetes, most batch systems) send SIGTERM some seconds before SIGKILL;
Ctrl-C sends SIGINT. With :func:`graceful_stop` installed (``mbrl run``, ``mbrl reproduce`` and
``mbrl sweep`` do), the first such signal raises :class:`Stopped` in the main thread at the
next safe point: the step in progress is abandoned, the last verified checkpoint stays the
resume point, the run's segment in ``run_info.json`` records ``stopped: signal`` with the
signal's name, the resume command is printed, and the process exits with 128 + the signal's
number (143 for SIGTERM, 130 for SIGINT). A second signal ends the process at once.

A safe point is anywhere outside a :func:`critical` block. The writers of a run folder (a
checkpoint's publication, ``run_info.json``, ``metrics.csv``) run inside one, so a signal
never leaves half a file or half a checkpoint behind: it is held until the block ends.

:class:`Stopped` is a :class:`KeyboardInterrupt`, so code that already treats Ctrl-C as "stop
now, keep what is saved" treats SIGTERM the same way.
"""

from __future__ import annotations

import contextlib
import os
import signal
import threading
from collections.abc import Iterator

__all__ = ["Stopped", "critical", "graceful_stop"]


class Stopped(KeyboardInterrupt):
    """The process was asked to stop by a signal (``signum``, ``name``)."""

    def __init__(self, signum: int) -> None:
        self.signum = signum
        self.name = signal.Signals(signum).name
        super().__init__(f"stopped by {self.name}")

    @property
    def exit_code(self) -> int:
        return 128 + self.signum


_state = {"depth": 0, "pending": None, "received": None}


def _handler(signum: int, frame) -> None:
    if _state["received"] is not None:         # the second signal: stop at once
        os._exit(128 + signum)
    _state["received"] = signum
    if _state["depth"]:
        _state["pending"] = signum             # raised when the critical block ends
        return
    raise Stopped(signum)


@contextlib.contextmanager
def critical() -> Iterator[None]:
    """A block that a stop signal does not interrupt: it takes effect when the block ends.

    Only the main thread defers signals (Python runs signal handlers there); elsewhere this
    does nothing.
    """
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    _state["depth"] += 1
    try:
        yield
    finally:
        _state["depth"] -= 1
        if not _state["depth"] and _state["pending"] is not None:
            signum, _state["pending"] = _state["pending"], None
            raise Stopped(signum)


@contextlib.contextmanager
def graceful_stop(signals: tuple[int, ...] = (signal.SIGTERM, signal.SIGINT)) -> Iterator[None]:
    """Turn the first of ``signals`` into :class:`Stopped` for the ``with`` block (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    previous = {s: signal.signal(s, _handler) for s in signals}
    _state.update(pending=None, received=None)
    try:
        yield
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)
        _state.update(pending=None, received=None)
