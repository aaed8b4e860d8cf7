"""Timing statistics for the cyclic executive: cheap to record every cycle, summarised on demand.

Each `Stat` keeps two views of one duration series (seconds):

* a sliding window of the last N values in a preallocated ring buffer (exact min/mean/p99/max
  over the window, computed only when a summary is asked for), and
* everything since start: count, min, max, sum, and a fixed log-spaced histogram (bins 1 %
  apart from 0.1 µs to 100 s) from which the p99 since start is read with ≤ 1 % error.

Recording one value costs a few hundred nanoseconds, allocates nothing and calls no numpy:
the ring and the histogram are ``array.array`` buffers, which the summaries (numpy, off the
hot path) read without copying through ``np.frombuffer``.
"""

from __future__ import annotations

import math
from array import array
from typing import Any

import numpy as np

_HIST_MIN = 1e-7  # s; everything below lands in bin 0
_HIST_RATIO = 1.01  # adjacent bin edges 1 % apart
_HIST_BINS = int(math.log(100.0 / _HIST_MIN) / math.log(_HIST_RATIO)) + 2
_INV_LOG_RATIO = 1.0 / math.log(_HIST_RATIO)
_INV_HIST_MIN = 1.0 / _HIST_MIN
_log = math.log

STAGES = ("read", "update", "write", "publish", "total", "wake")


class Stat:
    """One duration series: `add(seconds)` per cycle, `summary()` when reporting."""

    __slots__ = ("_hist", "_i", "_ring", "_size", "_sum", "count", "max", "min")

    def __init__(self, window: int = 10000):
        if window < 1:
            raise ValueError("window must be >= 1")
        self._ring = array("d", bytes(8 * window))
        self._size = window
        self._i = 0
        self.count = 0
        self.min = math.inf
        self.max = -math.inf
        self._sum = 0.0
        self._hist = array("q", bytes(8 * _HIST_BINS))

    def add(self, v: float) -> None:
        i = self._i
        self._ring[i] = v
        i += 1
        self._i = 0 if i == self._size else i
        self.count += 1
        self._sum += v
        if v < self.min:
            self.min = v
        if v > self.max:
            self.max = v
        if v <= _HIST_MIN:
            self._hist[0] += 1
        else:
            b = int(_log(v * _INV_HIST_MIN) * _INV_LOG_RATIO) + 1
            self._hist[b if b < _HIST_BINS else _HIST_BINS - 1] += 1

    @property
    def _filled(self) -> int:
        return self.count if self.count < self._size else self._size

    def _ring_view(self) -> np.ndarray:
        return np.frombuffer(self._ring, dtype=np.float64)

    def window_values(self) -> np.ndarray:
        """The last N values, oldest first."""
        ring = self._ring_view()
        if self._filled < self._size:
            return ring[: self._filled].copy()
        return np.concatenate((ring[self._i :], ring[: self._i]))

    def _quantiles_since_start(self, qs) -> list[float]:
        cum = np.cumsum(np.frombuffer(self._hist, dtype=np.int64))
        out = []
        for q in qs:
            b = int(np.searchsorted(cum, q * self.count, side="left"))
            if b >= _HIST_BINS:
                out.append(self.max)
            elif b == 0:
                out.append(min(self.max, _HIST_MIN))
            else:
                # geometric centre of the bin, confined to the observed range
                centre = _HIST_MIN * _HIST_RATIO ** (b - 0.5)
                out.append(min(max(centre, self.min), self.max))
        return out

    def window_summary(self) -> dict:
        """min/mean/p50/p99/max of the last N values (one partition, no sort, no copy of
        the ring's order: none of these depends on it)."""
        n = self._filled
        if n == 0:
            return {
                "n": 0,
                "min": math.nan,
                "mean": math.nan,
                "p50": math.nan,
                "p99": math.nan,
                "max": math.nan,
            }
        w = self._ring_view()[:n]
        # nearest-rank percentiles
        k50, k99 = (n - 1) // 2, min(n - 1, math.ceil(0.99 * n) - 1)
        part = np.partition(w, (k50, k99))
        return {
            "n": n,
            "min": float(w.min()),
            "mean": float(w.mean()),
            "p50": float(part[k50]),
            "p99": float(part[k99]),
            "max": float(w.max()),
        }

    def summary(self) -> dict:
        """min/mean/p50/p99/max over the window and since start (seconds)."""
        win = self.window_summary()
        if self.count:
            p50, p99 = self._quantiles_since_start((0.50, 0.99))
            tot = {
                "n": self.count,
                "min": self.min,
                "mean": self._sum / self.count,
                "p50": p50,
                "p99": p99,
                "max": self.max,
            }
        else:
            tot = {
                "n": 0,
                "min": math.nan,
                "mean": math.nan,
                "p50": math.nan,
                "p99": math.nan,
                "max": math.nan,
            }
        return {"window": win, "since_start": tot}


class LoopTiming:
    """Per-stage durations (read, update, write, publish, total) and wake-up latency
    (actual wake − deadline), plus the loop's overrun counters."""

    def __init__(self, window: int = 10000):
        self.window = window
        self.read = Stat(window)
        self.update = Stat(window)
        self.write = Stat(window)
        self.publish = Stat(window)
        self.total = Stat(window)
        self.wake = Stat(window)
        self.cycles = 0  # cycles executed
        self.overruns = 0  # cycles that ended after the next cycle's deadline
        self.missed = 0  # deadlines skipped without running (policy `skip`)
        self.late = 0  # cycles run after their deadline had already passed by a period
        self.gc_collections = 0
        self.gc_deferred = 0  # idle collections wanted but skipped for lack of slack

    def stats(self) -> dict[str, Stat]:
        return {s: getattr(self, s) for s in STAGES}

    def stage_summary(self, name: str, scale: float = 1e6) -> dict:
        """{window: {...}, since_start: {...}} of one stage, in µs (scale=1e6)."""
        s = getattr(self, name).summary()
        return {view: {k: (v * scale if k != "n" else v) for k, v in d.items()} for view, d in s.items()}

    def counters(self) -> dict:
        return {
            "cycles": self.cycles,
            "overruns": self.overruns,
            "missed": self.missed,
            "late": self.late,
            "gc_collections": self.gc_collections,
            "gc_deferred": self.gc_deferred,
        }

    def summary(self, scale: float = 1e6) -> dict:
        """All statistics in µs (scale=1e6) with the counters."""
        out: dict[str, Any] = {"unit": "us" if scale == 1e6 else f"s*{scale:g}"}
        for name in STAGES:
            out[name] = self.stage_summary(name, scale)
        out.update(self.counters())
        return out
