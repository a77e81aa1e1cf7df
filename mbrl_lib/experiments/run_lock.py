"""One writer per run folder: an exclusive lock held for the life of a run or a resume.

The lock is ``fcntl.flock`` on the file ``.lock`` inside the run folder. The kernel releases
it when the process that holds it ends, however it ends (kill -9 included), so no stale lock
can outlive its holder and nothing has to be cleaned up by hand. The holder writes its pid,
host and start time into the file, so that whoever finds the folder locked can be told who
writes it. (On NFS, Linux carries flock over as a byte-range lock, which the server enforces
between machines: the lock also holds for a Ray sweep over shared storage.)

Who takes it: :func:`~mbrl_lib.experiments.runner.run_experiment`, before it reads or writes
anything in the folder. ``mbrl run --resume`` on a folder that another process writes exits
with status 2 and names the holder; ``mbrl reproduce`` and ``mbrl sweep`` skip such a run and
take the next one; ``mbrl report`` and ``mbrl plot`` read the folder without waiting and mark
the run as under way (:func:`holder`).

A process that holds the lock may take it again (nested, counted): ``mbrl reproduce`` takes it
to decide whether a run is done, then runs it under the same lock.

>>> import tempfile
>>> folder = tempfile.mkdtemp()
>>> with hold(folder):
...     holder(folder)["pid"] == os.getpid()
True
>>> holder(folder) is None
True
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import platform
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

__all__ = ["LOCK_FILE", "RunLocked", "describe", "hold", "holder"]

LOCK_FILE = ".lock"

_held: dict[Path, list[Any]] = {}
"""Folders this process holds: resolved path -> [open lock file, nesting depth]."""


class RunLocked(RuntimeError):
    """The run folder is being written by another process (its pid and host are named)."""

    def __init__(self, folder: Path, who: dict[str, Any] | None) -> None:
        self.folder, self.who = folder, who
        super().__init__(f"{folder} is being written by {describe(who)}: only one process may run or "
                         "resume a run folder at a time; wait for it to end, or stop it first")


def describe(who: dict[str, Any] | None) -> str:
    """``pid 4242 on host vm (since 2026-12-24T20:40:00+0000)``, from :func:`holder`'s record."""
    if not who:
        return "another process (it has not written its name yet)"
    return f"pid {who.get('pid', '?')} on host {who.get('host', '?')} (since {who.get('since', '?')})"


def _key(folder: str | Path) -> Path:
    return Path(folder).resolve()


@contextlib.contextmanager
def hold(folder: str | Path) -> Iterator[None]:
    """Hold the folder's lock for the ``with`` block (the folder is made if missing).

    Raises :class:`RunLocked` at once, without waiting, if another process holds it.
    """
    key = _key(folder)
    if key in _held:                            # this process holds it already: nest
        _held[key][1] += 1
        try:
            yield
        finally:
            _held[key][1] -= 1
        return
    key.mkdir(parents=True, exist_ok=True)
    handle = open(key / LOCK_FILE, "a+")        # noqa: SIM115 - held open for the whole block
    try:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except OSError as err:
            if err.errno not in (errno.EWOULDBLOCK, errno.EAGAIN, errno.EACCES):
                raise
            raise RunLocked(Path(folder), _read(key / LOCK_FILE)) from None
        _write_holder(handle)
        _held[key] = [handle, 1]
        try:
            yield
        finally:
            del _held[key]
            with contextlib.suppress(OSError):   # the next holder writes its own record anyway
                handle.truncate(0)
                handle.flush()
    finally:
        handle.close()                          # closing releases the lock


def _write_holder(handle) -> None:
    record = {"pid": os.getpid(), "host": platform.node(), "since": time.strftime("%Y-%m-%dT%H:%M:%S%z")}
    try:
        handle.seek(0)
        handle.truncate(0)
        handle.write(json.dumps(record) + "\n")
        handle.flush()
    except OSError:
        pass     # a full disk must not keep the run from holding its lock: the record is a courtesy


def _read(path: Path) -> dict[str, Any] | None:
    try:
        return json.loads(path.read_text() or "null")
    except (OSError, ValueError):
        return None


def holder(folder: str | Path) -> dict[str, Any] | None:
    """Who holds the folder's lock (``pid``, ``host``, ``since``), or None if nobody does.

    Never waits. The holder's own process is reported as holding it too.
    """
    key = _key(folder)
    if key in _held:
        return _read(key / LOCK_FILE) or {"pid": os.getpid(), "host": platform.node()}
    path = key / LOCK_FILE
    if not path.exists():
        return None
    try:
        handle = open(path)                      # noqa: SIM115
    except OSError:
        return None
    with handle:
        try:
            fcntl.flock(handle.fileno(), fcntl.LOCK_SH | fcntl.LOCK_NB)
        except OSError:
            return _read(path) or {}
        fcntl.flock(handle.fileno(), fcntl.LOCK_UN)
        return None
