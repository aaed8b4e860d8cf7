"""Bounded, non-blocking hand-off from the real-time loop to telemetry and log sinks.

The loop produces one record per cycle and axis (see `grc_hil.telemetry.zenoh` for the record
shapes) and calls `sink.offer(record)` on every sink. `offer` never blocks, never allocates
beyond what the caller already built, never serialises: it stores a reference in a
preallocated slot of a single-producer single-consumer ring and returns True, or counts a
drop and returns False when the ring is full. A consumer thread of the sink drains the ring
and does the slow work (JSON, Zenoh, disk) off the real-time path.

Ownership: after `offer(record)` the record belongs to the sink; the loop must build a fresh
dict (and fresh lists/arrays) for each cycle and never mutate one it has offered.

Memory ordering: the producer writes the slot and then publishes it by advancing `_head`;
the consumer reads `_head`, then the slot, then advances `_tail`. Each index is written by
one side only, and CPython's global interpreter lock makes every attribute or list-item store
atomic and ordered, so no lock is needed (on a free-threaded build this module would need
atomics).
"""

from __future__ import annotations

import collections
import threading
import time
from collections.abc import Callable, Iterable
from typing import Any, Protocol, runtime_checkable


@runtime_checkable
class Sink(Protocol):
    """What the loop sees of a telemetry or log sink."""

    def offer(self, record: dict) -> bool:
        """Hand over one record without blocking; False means it was dropped (and counted)."""
        ...

    @property
    def counters(self) -> dict[str, Any]:
        """Counters of the sink (at least `dropped`), safe to read from any thread."""
        ...

    def close(self) -> None:
        """Drain what is queued, flush and release resources (not real-time)."""
        ...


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


class RingSink:
    """Base of the sinks: a `Ring` for the loop and a consumer thread for the slow work.

    Subclasses implement `_handle(batch)` (and optionally `_idle()` and `_finish()`); the
    thread calls them; exceptions there are counted, never propagated to the loop.
    `offer` is the ring's bound `put`, so the loop pays one method call and no more.
    """

    idle_s = 0.002  # consumer poll period when the ring is empty
    batch = 256  # records per batch; the thread yields the GIL between batches

    def __init__(self, ring_size: int = 65536, name: str = "sink"):
        self._ring = Ring(ring_size)
        self.offer: Callable[[dict], bool] = self._ring.put
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._name = name
        self.handler_errors = 0
        self.last_handler_error = ""

    # -- consumer thread -------------------------------------------------------------
    def _start_thread(self) -> None:
        self._thread = threading.Thread(target=self._run, name=self._name, daemon=True)
        self._thread.start()

    def _run(self) -> None:
        ring = self._ring
        while True:
            batch = ring.get_batch(self.batch)
            if batch:
                self._safe(self._handle, batch)
                time.sleep(0)  # let the loop thread take the GIL between batches
                continue
            self._safe(self._idle)
            if self._stop.is_set() and len(ring) == 0:
                break
            self._stop.wait(self.idle_s)
        self._safe(self._finish)

    def _safe(self, fn, *args) -> None:
        try:
            fn(*args)
        except Exception as exc:  # a sink bug must never take the process down
            self.handler_errors += 1
            self.last_handler_error = f"{type(exc).__name__}: {exc}"

    def _handle(self, batch: list[dict]) -> None:  # pragma: no cover - abstract
        raise NotImplementedError

    def _idle(self) -> None:
        pass

    def _finish(self) -> None:
        pass

    def _join(self, timeout: float | None = 30.0) -> None:
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout)

    @property
    def queued(self) -> int:
        return len(self._ring)

    @property
    def dropped(self) -> int:
        return self._ring.drops


class Fanout:
    """Several sinks behind one `offer`: the record goes to every sink.

    Returns True only if every sink accepted it; each sink counts its own drops.
    """

    def __init__(self, sinks: Iterable[Sink] = ()):
        self.sinks = list(sinks)
        self._offers = [s.offer for s in self.sinks]

    def add(self, sink: Sink) -> None:
        self.sinks.append(sink)
        self._offers = [s.offer for s in self.sinks]

    def offer(self, record: dict) -> bool:
        ok = True
        for offer in self._offers:
            if not offer(record):
                ok = False
        return ok

    @property
    def counters(self) -> dict[str, Any]:
        return {type(s).__name__: s.counters for s in self.sinks}

    @property
    def drops(self) -> dict[str, int]:
        """Ring drops per sink, the shape the loop puts into its `loop` records."""
        return {
            getattr(s, "sink_name", type(s).__name__): int(s.counters.get("dropped", 0)) for s in self.sinks
        }

    def close(self) -> None:
        for s in self.sinks:
            s.close()


# --- the loop's sinks ---------------------------------------------------------------------
class LoopSink(Protocol):
    """Where publish records go (telemetry, MCAP). `offer` must never block: accept the record
    into a bounded buffer and return True, or refuse it and return False (the loop counts it).
    Records are plain dicts (schemas `grc.loop.cycle/1`, `grc.loop.event/1`,
    `grc.loop.timing/1`, see `Loop`); a sink must not modify them.
    `close()` flushes what was accepted and releases resources; it may block."""

    def offer(self, record: dict) -> bool: ...
    def close(self) -> None: ...


class ListSink:
    """Keeps every record in memory (tests, short simulations)."""

    def __init__(self, capacity: int | None = None):
        self.records: list[dict] = []
        self.capacity = capacity
        self.dropped = 0
        self.closed = False

    def offer(self, record: dict) -> bool:
        if self.capacity is not None and len(self.records) >= self.capacity:
            self.dropped += 1
            return False
        self.records.append(record)
        return True

    def close(self) -> None:
        self.closed = True

    def of(self, kind: str) -> list[dict]:
        return [r for r in self.records if r["kind"] == kind]


class ThreadedSink:
    """Bounded hand-off to a consumer thread: `offer` appends to a deque (atomic under the
    GIL, no lock, no wake-up syscall) or refuses when `capacity` records are waiting; the
    consumer thread polls every `poll_s` and calls `consume(record)` for each, in order.
    `close()` drains everything that was accepted, then calls `on_close()`.
    The base for the Zenoh and MCAP sinks."""

    def __init__(
        self,
        consume: Callable[[dict], None],
        capacity: int = 4096,
        poll_s: float = 0.005,
        on_close: Callable[[], None] | None = None,
        name: str = "sink",
    ):
        self._consume = consume
        self._on_close = on_close
        self.capacity = capacity
        self.poll_s = poll_s
        self._q: collections.deque = collections.deque()
        self.dropped = 0
        self.consumed = 0
        self.consume_errors = 0
        self.last_error: str | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name=name, daemon=True)
        self._thread.start()

    def offer(self, record: dict) -> bool:
        if len(self._q) >= self.capacity:
            self.dropped += 1
            return False
        self._q.append(record)
        return True

    def _drain(self) -> None:
        q = self._q
        while q:
            r = q.popleft()
            try:
                self._consume(r)
                self.consumed += 1
            except Exception as exc:  # a broken consumer must not kill the hand-off
                self.consume_errors += 1
                self.last_error = f"{type(exc).__name__}: {exc}"

    def _run(self) -> None:
        while not self._stop.wait(self.poll_s):
            self._drain()
        self._drain()

    def close(self) -> None:
        if not self._stop.is_set():
            self._stop.set()
            self._thread.join()
            if self._on_close is not None:
                self._on_close()
