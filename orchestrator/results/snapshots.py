"""The clouds of a trial, as its replay needs them (`gazelab replay`, orchestrator/report/replay.py):
what visual memory believed after each fixation, thinned, stored beside the event log.

The event log holds what happened (fixations, decisions, actions, outcomes, spawns); it does not
hold the particle clouds, which memory publishes with every event's beliefs
(`memory/beliefs/<tag>`, PROTOCOL.md). The orchestrator's collector reads the beliefs of the
frame events (one per fixation: the memory after that look, on which the gaze chose the next one)
and keeps of each landmark:

* the mean and the covariance of its whole cloud (J particles, equally weighted: the beliefs carry
  no weights, and what the arms and the gaze plan on is the cloud as sent);
* THIN particles of it taken by a fixed stride (indices round(linspace(0, J-1, THIN))), so no
  random generator is drawn from and the same trial gives the same snapshots; stored as int16
  tenths of a millimetre (±3.2 m, more than any table).

Each snapshot is one row of the store's `snapshots` table (schema 5), its landmarks as msgpack
compressed with zlib. The event log is not touched: its records and their numbers are what they
were (tools/reference_logs.py compares them). The storage is bounded: at most THIN particles per
landmark, and at most MAX_BYTES of snapshots per trial; the snapshots after the cap are not kept
(the replay says from when the clouds are missing), so a trial can never store more.
docs/results.md, 'Pictures of a trial', has the measured size.
"""
from __future__ import annotations

import functools
import zlib

import msgspec
import numpy as np

THIN = 32                       # particles kept per landmark and snapshot
SCALE = 1e4                     # stored as int16 units of 0.1 mm
MAX_BYTES = 1 << 20             # snapshots kept per trial, compressed bytes (1 MiB)
_LIMIT = 32767 / SCALE


@functools.lru_cache(maxsize=64)
def thin_indices(j: int, n: int = THIN) -> np.ndarray:
    """The particles kept of a cloud of j: n spread evenly through it by index (all if j <= n);
    computed once per size and shared by every snapshot, so read-only."""
    idx = np.arange(j) if j <= n else np.round(np.linspace(0, j - 1, n)).astype(int)
    idx.flags.writeable = False
    return idx


def _cov(p: np.ndarray) -> np.ndarray:
    """np.cov(p.T, bias=True) of particles p (J, 2), J > 1, by its own steps (a C-ordered copy of
    the rows, their means taken out, X Xᵀ times 1/J) without its argument handling: the same bits."""
    x = np.array(p.T, dtype=float)
    x -= x.mean(axis=1)[:, None]
    c = np.dot(x, x.T.conj())
    c *= np.true_divide(1, x.shape[1])
    return c


def landmark_entry(lid: str, kind: str, particles, last_seen: float) -> dict:
    """One landmark of a snapshot: mean and covariance of the whole cloud, and its thinned particles."""
    p = np.asarray(particles, dtype=float).reshape(-1, 2)
    mean = p.mean(axis=0) if len(p) else np.zeros(2)
    cov = _cov(p) if len(p) > 1 else np.zeros((2, 2))
    kept = np.clip(p[thin_indices(len(p))], -_LIMIT, _LIMIT)
    return {"id": lid, "kind": kind, "last_seen": float(last_seen), "n": int(len(p)),
            "mean": [float(mean[0]), float(mean[1])],
            "cov": [float(cov[0, 0]), float(cov[0, 1]), float(cov[1, 1])],
            "xy": np.round(kept * SCALE).astype("<i2").tobytes()}


def from_beliefs(msg: dict) -> dict:
    """A snapshot of a beliefs message (as decoded by protocol.codec.receive): seq, t, landmarks."""
    return {"seq": int(msg["seq"]), "t": float(msg["t"]),
            "landmarks": [landmark_entry(b["id"], b["kind"], b["particles"], b["last_seen"]) for b in msg["landmarks"]]}


def encode(snapshot: dict) -> bytes:
    """The stored form of a snapshot's landmarks (msgpack, zlib)."""
    return zlib.compress(msgspec.msgpack.encode(snapshot["landmarks"]), 6)


def decode(blob: bytes) -> list[dict]:
    """A stored snapshot's landmarks, with `particles` (THIN x 2 float, m) and `mean`, `cov` (2 x 2) arrays."""
    out = []
    for lm in msgspec.msgpack.decode(zlib.decompress(blob)):
        xy = np.frombuffer(lm.pop("xy"), dtype="<i2").reshape(-1, 2).astype(float) / SCALE
        c = lm["cov"]
        out.append({**lm, "particles": xy, "mean": np.asarray(lm["mean"], dtype=float),
                    "cov": np.array([[c[0], c[1]], [c[1], c[2]]])})
    return out


class Recorder:
    """What the collector keeps of a trial's frame beliefs: encoded snapshots, within MAX_BYTES."""

    def __init__(self, max_bytes: int = MAX_BYTES):
        self.max_bytes = max_bytes
        self.rows: list[tuple[int, float, bytes]] = []      # (seq, t, blob)
        self.bytes = 0
        self.dropped = 0                                    # snapshots left out past the cap
        self._seqs: set[int] = set()

    def add(self, msg: dict):
        if msg["seq"] in self._seqs:                        # a repeat of an event's beliefs: once
            return
        self._seqs.add(msg["seq"])
        blob = encode(from_beliefs(msg))
        if self.bytes + len(blob) > self.max_bytes:
            self.dropped += 1
            return
        self.rows.append((int(msg["seq"]), float(msg["t"]), blob))
        self.bytes += len(blob)
