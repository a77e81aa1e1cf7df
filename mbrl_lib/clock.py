"""A run's clock: wall time that leaves out the time the process spent stopped.

A scheduler may pause a job with SIGSTOP and continue it hours later with SIGCONT. A plain
monotonic clock counts that pause as work, so an iteration that was paused looks slow: the
time budget (``--hours``) then stops a run early, and ``mbrl reproduce --dry-run`` predicts
the rest from a time the machine never spent.

No clock of the operating system leaves a process's stopped time out, so the clock watches
for it. A daemon thread wakes every :data:`TICK` seconds; when it wakes much later than that,
either the whole process was stopped or another thread held the interpreter lock that long.
The two are told apart by the process's CPU time over the gap: a stopped process uses none,
a busy one uses about the gap or more. Only a gap of more than :data:`MIN_GAP` seconds with
under half of it in CPU time counts, and then as the gap less the CPU time and one tick; a
pause shorter than that is counted as run time (it is also too short to matter).

``now()`` is what every timer of a run reads (iteration times, the budget, the wall time in
metrics.csv): ``time.monotonic()`` less the stopped time seen so far.

>>> t0 = now(); t1 = now()
>>> 0.0 <= t1 - t0 < 1.0
True
"""

from __future__ import annotations

import threading
import time

__all__ = ["MIN_GAP", "TICK", "Stopwatch", "now", "stopped_seconds", "watch"]

TICK = 0.25
"""Seconds between two looks of the watching thread."""
MIN_GAP = 2.0
"""A gap between two looks shorter than this is never counted as stopped time."""

_lock = threading.Lock()
_stopped = 0.0
_thread: threading.Thread | None = None


def _count_gap(gap: float, cpu: float) -> float:
    """Stopped seconds in a gap of ``gap`` wall seconds during which the process used ``cpu``
    CPU seconds (0 unless it looks like a stop; see the module docstring)."""
    if gap <= MIN_GAP or cpu >= 0.5 * gap:
        return 0.0
    return max(0.0, gap - cpu - TICK)


def _watch_loop() -> None:
    global _stopped
    last, last_cpu = time.monotonic(), time.process_time()
    while True:
        time.sleep(TICK)
        wall, cpu = time.monotonic(), time.process_time()
        stopped = _count_gap(wall - last, cpu - last_cpu)
        if stopped:
            with _lock:
                _stopped += stopped
        last, last_cpu = wall, cpu


def watch() -> None:
    """Start the watching thread (once per process; later calls do nothing)."""
    global _thread
    with _lock:
        if _thread is None or not _thread.is_alive():
            _thread = threading.Thread(target=_watch_loop, name="mbrl-stop-watch", daemon=True)
            _thread.start()


def stopped_seconds() -> float:
    """Seconds this process has spent stopped since :func:`watch` was first called."""
    with _lock:
        return _stopped


def now() -> float:
    """Monotonic seconds less the stopped time seen so far (start the watch first: :func:`watch`)."""
    return time.monotonic() - stopped_seconds()


class Stopwatch:
    """Seconds since it was made, plus ``already``; time the process spent stopped (SIGSTOP)
    is left out (see the module docstring)."""

    def __init__(self, already: float = 0.0) -> None:
        self.already = already
        self.start = now()

    @property
    def total(self) -> float:
        return self.already + now() - self.start
