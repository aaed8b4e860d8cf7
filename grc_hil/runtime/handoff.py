"""The one hand-off from the real-time loop to its sinks: a `Sink` protocol and a ring.

The loop offers every record (grc_hil.runtime.records: flat tuples) to every sink with
`sink.offer(record)`. `offer` never blocks and never builds anything: a `RingSink` stores
the reference in a preallocated slot of a single-producer single-consumer `Ring` and
returns True, or counts a drop and returns False when the ring is full. Records are
immutable tuples, so a sink may keep them as they are.

The slow work (decoding, JSON, Zenoh, disk) runs off the loop's time, in one of three ways
(`RingSink.mode`):

* ``"gated"`` (the daemon): a consumer thread works only inside the windows the loop grants
  after each cycle, `Sink.idle(until, now)`, until `until` on the monotonic clock (the loop
  passes its next wake-up less a margin). It stops before the loop wakes, so it never holds
  the GIL when a cycle wants it; I/O that releases the GIL (fsync, a blocked Zenoh put) may
  run past the window.
* ``"inline"`` (simulations): the loop's own thread drains the ring in `idle`, until `now()`
  reaches `until`; under a FakeClock that is everything, every cycle. Deterministic, no
  thread.
* ``"thread"`` (standalone use, tests): a free-running consumer thread, polling every
  `idle_s`.

Memory ordering: the producer writes the slot and then publishes it by advancing `_head`;
the consumer reads `_head`, then the slot, then advances `_tail`. Each index is written by
one side only, and CPython's global interpreter lock makes every attribute or list-item store
atomic and ordered, so no lock is needed (a free-threaded build would need atomics).
"""

from __future__ import annotations

import logging
import math
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any

from grc_hil.runtime.records import as_dicts

log = logging.getLogger(__name__)

MODES = ("gated", "inline", "thread")


class Sink:
    """What the loop sees of a telemetry or log sink (the one sink protocol).

    `offer` must never block. `idle(until, now)` is the loop's idle window after a cycle
    (`now` the loop's clock, `until` on it); the default does nothing. `close()` flushes what
    was accepted and releases resources; it may block."""

    #: name in the loop's and the status counters
    sink_name = "sink"

    def offer(self, record: tuple) -> bool:  # pragma: no cover - abstract
        """Hand over one record without blocking; False means it was dropped (and counted)."""
        raise NotImplementedError

    def idle(self, until: float, now: Callable[[], float]) -> None:
        """Work that may use the loop's idle time until `until` (default: none)."""

    @property
    def counters(self) -> dict[str, Any]:
        """Counters of the sink (at least `dropped`), safe to read from any thread."""
        return {}

    def close(self) -> None:
        """Drain what is queued, flush and release resources (not real-time)."""


class Ring:
    """Single-producer single-consumer bounded ring of object references.

    `put` is the only producer-side call; `get_batch` and `__len__` are consumer-side.
    Capacity is rounded up to a power of two so the slot index is a mask, not a modulo.
    """

    __slots__ = ("_buf", "_cap", "_head", "_mask", "_tail", "drops")

    def __init__(self, capacity: int = 65536):
        if capacity < 2:
            raise ValueError("ring capacity must be at least 2")
        cap = 1 << (int(capacity) - 1).bit_length()
        self._buf: list[Any] = [None] * cap
        self._cap = cap
        self._mask = cap - 1
        self._head = 0  # next slot to write; written by the producer only
        self._tail = 0  # next slot to read; written by the consumer only
        self.drops = 0  # producer-side count of rejected puts

    @property
    def capacity(self) -> int:
        return self._cap

    def put(self, item: Any) -> bool:
        """Store `item`; return False (and count a drop) when the ring is full. Never blocks."""
        h = self._head
        if h - self._tail >= self._cap:
            self.drops += 1
            return False
        self._buf[h & self._mask] = item
        self._head = h + 1
        return True

    def get_batch(self, max_items: int = 256) -> list[Any]:
        """Take up to `max_items` items in order (consumer side); empty list if none."""
        t = self._tail
        n = min(self._head - t, max_items)
        if n <= 0:
            return []
        buf, mask = self._buf, self._mask
        out = []
        for i in range(t, t + n):
            j = i & mask
            out.append(buf[j])
            buf[j] = None  # release the record early
        self._tail = t + n
        return out

    def __len__(self) -> int:
        return self._head - self._tail

    @property
    def accepted(self) -> int:
        return self._head


class RingSink(Sink):
    """A `Ring` for the loop and a consumer (see the module docstring's modes).

    Subclasses implement `_handle(batch)` (and optionally `_idle()` and `_finish()`); the
    consumer calls them; exceptions there are counted, never propagated to the loop.
    `offer` is the ring's bound `put`, so the loop pays one method call and no more.
    """

    idle_s = 0.002  # thread mode: poll period when the ring is empty; gated: longest wait
    batch = 256  # records per batch (thread and inline modes)
    gated_batch = 2  # gated mode: records per step, so a step ends well inside the window
    # gated: from the window's end to the loop's next deadline (the loop's SINK_MARGIN_S plus
    # its default spin_s); a step ending later could hold the GIL while a cycle runs
    guard_s = 300e-6

    def __init__(self, ring_size: int = 65536, name: str = "sink", mode: str = "thread"):
        if mode not in MODES:
            raise ValueError(f"sink mode {mode!r} is not one of {', '.join(MODES)}")
        self._ring = Ring(ring_size)
        self.offer: Callable[[tuple], bool] = self._ring.put  # type: ignore[assignment]
        self.mode = mode
        self._stop = threading.Event()
        self._wake = threading.Event()
        self._until = -math.inf  # gated: end of the current window (time.monotonic)
        self._thread: threading.Thread | None = None
        self._name = name
        self.handler_errors = 0
        self.last_handler_error = ""
        self.windows = 0  # gated/inline: idle windows granted by the loop
        # gated: steps that ended after their window, and by how much at most (s): how long
        # the consumer could hold the GIL into the loop's margin before its next wake-up
        self.steps_past = 0
        self.steps_into_cycle = 0  # ... and past the loop's next deadline (guard_s after the window)
        self.max_past_s = 0.0

    # -- loop side ----------------------------------------------------------------------
    def idle(self, until: float, now: Callable[[], float]) -> None:
        if self.mode == "gated":
            self.windows += 1
            self._until = until
            self._wake.set()
        elif self.mode == "inline":
            self.windows += 1
            ring = self._ring
            while len(ring) and now() < until:
                self._safe(self._handle, ring.get_batch(self.batch))
            self._safe(self._idle)

    # -- consumer ----------------------------------------------------------------------
    def _start_thread(self) -> None:
        if self.mode == "inline":
            return
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        if self.mode == "gated":
            self._run_gated()
        else:
            self._run_free()
        self._drain_all()

    def _run_free(self) -> None:
        ring = self._ring
        while True:
            batch = ring.get_batch(self.batch)
            if batch:
                self._safe(self._handle, batch)
                time.sleep(0)  # let the loop thread take the GIL between batches
                continue
            self._safe(self._idle)
            if self._stop.is_set():
                return
            self._stop.wait(self.idle_s)

    def _run_gated(self) -> None:
        ring, clock, step = self._ring, time.monotonic, self.gated_batch
        cost = 0.0  # running estimate of one step's duration: no step starts that would not fit
        while True:  # not `while not ...`: see Loop.run (CPython 3.11 specializes this loop)
            if self._stop.is_set():
                break
            self._wake.wait(self.idle_s)
            self._wake.clear()
            until = self._until
            t = clock()
            while t + cost < until and len(ring):
                self._safe(self._handle, ring.get_batch(step))
                t1 = clock()
                cost += 0.125 * (t1 - t - cost)
                t = t1
                past = t - until
                if past > 0.0:  # the step ran into the loop's margin
                    self.steps_past += 1
                    if past > self.guard_s:
                        self.steps_into_cycle += 1
                    if past > self.max_past_s:
                        self.max_past_s = past
            if t + cost < until:
                self._safe(self._idle)

    def _drain_all(self) -> None:
        ring = self._ring
        while len(ring):
            self._safe(self._handle, ring.get_batch(self.batch))
        self._safe(self._idle)
        self._safe(self._finish)

    def _safe(self, fn, *args) -> None:
        try:
            fn(*args)
        except Exception as exc:  # a sink bug must never take the process down
            self.handler_errors += 1
            self.last_handler_error = f"{type(exc).__name__}: {exc}"

    def _handle(self, batch: list[tuple]) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _idle(self) -> None:
        pass

    def _finish(self) -> None:
        pass

    def _join(self, timeout: float | None = 30.0) -> None:
        """Stop the consumer after it drained the ring (inline: drain here)."""
        self._stop.set()
        self._wake.set()
        if self._thread is None:
            self._drain_all()
        elif self._thread is not threading.current_thread():
            self._thread.join(timeout)

    @property
    def queued(self) -> int:
        return len(self._ring)

    @property
    def dropped(self) -> int:
        return self._ring.drops


class Fanout(Sink):
    """Several sinks behind one `offer`: the record goes to every sink.

    Returns True only if every sink accepted it; each sink counts its own drops."""

    sink_name = "fanout"

    def __init__(self, sinks: Iterable[Sink] = ()):
        self.sinks = list(sinks)
        self._offers = [s.offer for s in self.sinks]

    def add(self, sink: Sink) -> None:
        self.sinks.append(sink)
        self._offers = [s.offer for s in self.sinks]

    def offer(self, record: tuple) -> bool:
        ok = True
        for offer in self._offers:
            if not offer(record):
                ok = False
        return ok

    def idle(self, until: float, now: Callable[[], float]) -> None:
        for s in self.sinks:
            s.idle(until, now)

    @property
    def counters(self) -> dict[str, Any]:
        return {s.sink_name: s.counters for s in self.sinks}

    @property
    def drops(self) -> dict[str, int]:
        """Ring drops per sink."""
        return {s.sink_name: int(s.counters.get("dropped", 0)) for s in self.sinks}

    def close(self) -> None:
        for s in self.sinks:
            try:
                s.close()
            except Exception as exc:
                log.warning("sink %s did not close cleanly: %s", s.sink_name, exc)


class ListSink(Sink):
    """Keeps every record in memory (tests, short simulations); `of(kind)` decodes them."""

    sink_name = "list"

    def __init__(self, capacity: int | None = None):
        self.records: list[tuple] = []
        self.capacity = capacity
        self.dropped = 0
        self.closed = False

    def offer(self, record: tuple) -> bool:
        if self.capacity is not None and len(self.records) >= self.capacity:
            self.dropped += 1
            return False
        self.records.append(record)
        return True

    @property
    def counters(self) -> dict[str, Any]:
        return {"dropped": self.dropped, "kept": len(self.records)}

    def close(self) -> None:
        self.closed = True

    def of(self, kind: str) -> list[dict]:
        """The records as dicts (`grc_hil.runtime.records.as_dicts`) of one kind: cycle,
        event or timing."""
        return [r for r in as_dicts(self.records) if r["kind"] == kind]
