"""Transitions on disk: every state stored once, then compressed without loss.

A replay buffer holds ``(s, a, r, s', terminated)`` rows, and within an episode the next state
of one row is the state of a later row: the next one when episodes are stored one after
another, ``num_envs`` rows on when a vector environment interleaves its episodes, a whole
rollout batch on for model rollouts. Storing ``next_obs`` beside ``obs`` therefore stores
almost every state twice (99.8% of the rows of a cheetah run). Here ``next_obs[i]`` is kept
only where no row of ``obs`` holds the same bits (episode ends, truncations, the last rows);
everywhere else the file keeps the offset ``j - i`` of the row ``j`` whose ``obs`` it equals,
and loading copies that row back. The match is on the bytes, so the round trip is exact
for every value, NaN and -0.0 included.

Each array is then byte-shuffled (the k-th byte of every element together: a float's
exponent bytes repeat, its mantissa bytes do not) and compressed with zlib. Measured on
committed checkpoints (``halfcheetah_multi_iter`` after 12 iterations, 65,000 transitions,
21-dimensional states): 11.6 MB as ``np.savez_compressed`` of the five arrays, 6.6 MB with
each state once, 6.0 MB byte-shuffled as well (0.7 s to write). lzma instead of zlib gave
5.8 MB at 9x the time, so zlib it is.

The file is an ``.npz`` (uncompressed zip) of uint8 blobs with each array's dtype and shape;
:func:`read` also reads the plain layout that ``ReplayBuffer.save`` wrote before (``obs``,
``act``, ``rew``, ``next_obs``, ``terminated`` as arrays), so older checkpoints still load.

>>> import numpy as np, tempfile, os
>>> obs = np.arange(8, dtype=np.float32).reshape(4, 2)
>>> rows = {"obs": obs[:3], "act": np.ones((3, 1), np.float32), "rew": np.zeros(3, np.float32),
...         "next_obs": obs[1:], "terminated": np.zeros(3, bool)}
>>> path = os.path.join(tempfile.mkdtemp(), "b.npz")
>>> write(path, rows, meta=np.array([2, 1, 10]))
>>> back, meta = read(path)
>>> bool(np.array_equal(back["next_obs"], obs[1:])), meta.tolist()
(True, [2, 1, 10])
"""

from __future__ import annotations

import zlib
from pathlib import Path

import numpy as np

__all__ = ["FIELDS", "FORMAT", "find_next_rows", "read", "write"]

FIELDS = ("obs", "act", "rew", "next_obs", "terminated")
FORMAT = 2
"""1: the five arrays as they are (np.savez_compressed); 2: this module's layout."""
NO_ROW = np.iinfo(np.int32).min
"""The offset of a row whose next state is stored itself."""


def _rows_as_bytes(a: np.ndarray) -> np.ndarray:
    a = np.ascontiguousarray(a)
    return a.view(np.dtype((np.void, a.dtype.itemsize * a.shape[1]))).ravel()


def find_next_rows(obs: np.ndarray, next_obs: np.ndarray) -> np.ndarray:
    """For each row ``i``, a row ``j`` with ``obs[j]`` bit-equal to ``next_obs[i]``, or -1.

    Where several rows hold the same state, the first is taken (any of them restores the
    same bits).
    """
    if len(obs) == 0:
        return np.zeros(0, np.int64)
    states, first = np.unique(_rows_as_bytes(obs), return_index=True)
    wanted = _rows_as_bytes(next_obs)
    at = np.minimum(np.searchsorted(states, wanted), len(states) - 1)
    return np.where(states[at] == wanted, first[at], -1)


def _shuffled(a: np.ndarray) -> bytes:
    raw = np.ascontiguousarray(a).view(np.uint8).reshape(-1, a.dtype.itemsize)
    return zlib.compress(raw.T.tobytes(), 6)


def _unshuffled(blob: np.ndarray, dtype: np.dtype, shape: tuple[int, ...]) -> np.ndarray:
    raw = np.frombuffer(zlib.decompress(blob.tobytes()), np.uint8)
    n = int(np.prod(shape, dtype=np.int64))
    out = raw.reshape(dtype.itemsize, n).T.copy().view(dtype)
    return out.reshape(shape)


def write(path: str | Path, rows: dict[str, np.ndarray], meta: np.ndarray) -> None:
    """Write the five fields of ``rows`` (oldest first) and ``meta`` to ``path``."""
    obs, next_obs = rows["obs"], rows["next_obs"]
    link = find_next_rows(obs, next_obs)
    linked = link >= 0
    offset = np.where(linked, link - np.arange(len(obs)), NO_ROW).astype(np.int32)
    arrays = {"obs": obs, "act": rows["act"], "rew": rows["rew"], "terminated": rows["terminated"],
              "next_offset": offset, "next_obs_stored": next_obs[~linked]}
    out = {"format": np.array([FORMAT]), "meta": np.asarray(meta)}
    for name, a in arrays.items():
        out[name] = np.frombuffer(_shuffled(a), np.uint8)
        out[f"{name}.dtype"] = np.array(a.dtype.str)
        out[f"{name}.shape"] = np.array(a.shape, np.int64)
    np.savez(Path(path), **out)


def read(path: str | Path) -> tuple[dict[str, np.ndarray], np.ndarray]:
    """The five fields and the ``meta`` array of a file written by :func:`write` (or by the
    plain layout of format 1)."""
    with np.load(Path(path)) as data:
        if "format" not in data:                         # format 1: the arrays themselves
            return {f: data[f] for f in FIELDS}, data["meta"]
        if int(data["format"][0]) != FORMAT:
            raise ValueError(f"{path}: transitions in format {int(data['format'][0])}; this mbrl_lib reads "
                             f"formats 1 and {FORMAT}")
        a = {name: _unshuffled(data[name], np.dtype(str(data[f"{name}.dtype"])), tuple(data[f"{name}.shape"]))
             for name in ("obs", "act", "rew", "terminated", "next_offset", "next_obs_stored")}
        meta = data["meta"]
    obs, offset = a["obs"], a["next_offset"]
    linked = offset != NO_ROW
    next_obs = np.empty_like(obs)
    next_obs[linked] = obs[np.flatnonzero(linked) + offset[linked]]
    next_obs[~linked] = a["next_obs_stored"]
    return {"obs": obs, "act": a["act"], "rew": a["rew"], "next_obs": next_obs, "terminated": a["terminated"]}, meta
