"""MCAP log of the loop's records, written off the loop's time (see grc_hil.runtime.handoff).

    with McapLogger("run.mcap", node="rig1", profile_text=yaml_text, config_text=cfg) as log:
        log.offer(record)          # loop side: never blocks, False = dropped (counted)
    log.counters                   # written, durable, dropped, lost, errors, segments, ...

Layout (Foxglove opens it as is): one channel per Zenoh key, topics `/grc/<axis>/state`,
`/grc/<axis>/command`, `/grc/loop` and `/grc/events`; `jsonschema` schemas (the same JSON
Schemas as the Zenoh payloads, grc_hil.telemetry.schemas; a state channel's schema lists its
axis' states, controls and integral layers from the START record, whatever the first
message carries) and `json` messages, events as `foxglove.Log` (`name` = node[/axis],
`file` = event code, `line` = 0). Log time is the loop's own time base (the messages'
`wall`): Unix time in the daemon, simulated time in a simulation. The profile and the daemon config are
attachments (`profile.yaml`, `config.yaml`), and a `grc_hil` metadata record names the node,
version, segment and settings. Chunks are LZ4-compressed, `chunk_size` bytes uncompressed
(default 256 KiB), and closed at least every `flush_interval_s` (default 1 s) so a quiet run
does not keep data in memory.

Rotation: with `rotate_bytes` and/or `rotate_seconds`, a new segment starts when the current
one reaches the size or age: `run.mcap`, `run.001.mcap`, `run.002.mcap`, ... Each segment is
a complete file with its own schemas, channels, attachments and summary.

Fsync policy (`fsync`): "chunk" (default) fsyncs after every completed chunk, so a crash or
SIGKILL loses at most the chunk in flight (<= chunk_size bytes or flush_interval_s of data);
"interval" fsyncs at most every `fsync_interval_s`; "none" leaves it to the OS. Closing always
fsyncs. `grc-hil recover FILE` rebuilds a valid file from the completed chunks of a file that
lost its summary (see `recover`).

Trouble with the disk never reaches the loop: a file that cannot be opened (missing or
unwritable directory) or a write that fails (ENOSPC, EIO) puts the logger in the `degraded`
state, records an event (`events`, `on_event` callback, code `mcap.open_failed` or
`mcap.write_failed`) and counts `errors`; records that arrive afterwards are drained and
counted as `lost`. With `retry_s` set the logger tries a new segment after that long;
otherwise logging stops for the run. `strict=True` makes a failure to open the first file
raise InputError instead (for CLI commands where no log means no point in running).
"""

from __future__ import annotations

import collections
import errno
import json
import logging
import os
import threading
import time
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import IO, Any, BinaryIO, cast

from mcap.records import Attachment, Channel, Metadata, Schema
from mcap.records import Message as McapMessage
from mcap.stream_reader import StreamReader
from mcap.writer import CompressionType, Writer

from grc_hil import __version__
from grc_hil.errors import InputError
from grc_hil.files import open_regular
from grc_hil.telemetry.encoding import dumps, to_foxglove_log, topic_of
from grc_hil.telemetry.records import Message, MessageSink
from grc_hil.telemetry.schemas import LOG_SCHEMA_NAME, channel_schema

log = logging.getLogger(__name__)

FSYNC_POLICIES = ("chunk", "interval", "none")
__all__ = ["LOG_SCHEMA_NAME", "McapLogger", "recover", "segment_path", "topic_of"]


def segment_path(base: str | os.PathLike, index: int) -> Path:
    """Path of rotation segment `index`: the base path, then base.001.mcap, base.002.mcap, ..."""
    base = Path(base)
    if index == 0:
        return base
    suffix = base.suffix or ".mcap"
    stem = base.name[: -len(base.suffix)] if base.suffix else base.name
    return base.with_name(f"{stem}.{index:03d}{suffix}")


class _CountingStream:
    """Write-through wrapper: counts bytes (a chunk was completed when the count moves)."""

    def __init__(self, raw: BinaryIO):
        self.raw = raw
        self.count = 0

    def write(self, data: bytes) -> int:
        self.raw.write(data)
        self.count += len(data)
        return len(data)

    def tell(self) -> int:
        return self.count

    def flush(self) -> None:
        self.raw.flush()

    def fsync(self) -> bool:
        self.raw.flush()
        fileno = getattr(self.raw, "fileno", None)
        if fileno is None:
            return False
        try:
            fd = fileno()
        except (OSError, ValueError, AttributeError):
            return False
        os.fsync(fd)
        return True

    def close(self) -> None:
        self.raw.close()


class _Segment:
    """One open MCAP file."""

    def __init__(self, path: Path, raw: BinaryIO, chunk_size: int, compression: CompressionType):
        self.path = path
        self.stream = _CountingStream(raw)
        # the writer needs write() and tell(); the counting wrapper is its whole stream interface
        self.writer = Writer(cast(IO[Any], self.stream), chunk_size=chunk_size, compression=compression)
        self.schemas: dict[str, int] = {}
        self.channels: dict[str, int] = {}
        self.seq: dict[int, int] = collections.defaultdict(int)
        self.opened = time.monotonic()
        self.messages = 0
        self.in_chunks = 0  # messages inside chunks already handed to the OS
        self.synced = 0  # messages inside chunks already fsynced
        self.last_chunk = time.monotonic()
        self.last_fsync = time.monotonic()


class McapLogger(MessageSink):
    """The MCAP sink. See the module docstring for layout, rotation, fsync and degradation."""

    sink_name = "mcap"

    def __init__(
        self,
        path: str | os.PathLike,
        *,
        node: str = "local",
        profile_text: str | None = None,
        profile_name: str = "profile.yaml",
        config_text: str | None = None,
        config_name: str = "config.yaml",
        metadata: Mapping[str, str] | None = None,
        chunk_size: int = 256 * 1024,
        compression: str = "lz4",
        rotate_bytes: int | None = None,
        rotate_seconds: float | None = None,
        fsync: str = "chunk",
        fsync_interval_s: float = 1.0,
        flush_interval_s: float = 1.0,
        ring_size: int = 1 << 17,
        retry_s: float | None = None,
        strict: bool = False,
        on_event: Callable[[dict], None] | None = None,
        opener: Callable[[Path], BinaryIO] | None = None,
        start: bool = True,
        mode: str = "thread",
    ):
        super().__init__(node, ring_size, name=f"mcap-{node}", mode=mode)
        if fsync not in FSYNC_POLICIES:
            raise InputError(f"fsync policy {fsync!r} must be one of {', '.join(FSYNC_POLICIES)}")
        if compression not in ("lz4", "zstd", "none"):
            raise InputError(f"compression {compression!r} must be lz4, zstd or none")
        if chunk_size < 1024:
            raise InputError(f"chunk_size {chunk_size} must be at least 1024 bytes")
        if rotate_bytes is not None and rotate_bytes < 4 * chunk_size:
            raise InputError(
                f"rotate_bytes {rotate_bytes} must be at least 4 chunks ({4 * chunk_size} bytes)"
            )
        if rotate_seconds is not None and rotate_seconds <= 0:
            raise InputError("rotate_seconds must be > 0")
        self.base = Path(path)
        self.node = node
        self.profile_text, self.profile_name = profile_text, profile_name
        self.config_text, self.config_name = config_text, config_name
        self.user_metadata = {str(k): str(v) for k, v in (metadata or {}).items()}
        self.chunk_size = int(chunk_size)
        self.compression = {
            "lz4": CompressionType.LZ4,
            "zstd": CompressionType.ZSTD,
            "none": CompressionType.NONE,
        }[compression]
        self.rotate_bytes = rotate_bytes
        self.rotate_seconds = rotate_seconds
        self.fsync = fsync
        self.fsync_interval_s = float(fsync_interval_s)
        self.flush_interval_s = float(flush_interval_s)
        self.retry_s = retry_s
        self.on_event = on_event
        self._opener = opener or (lambda p: open(p, "wb"))
        self._seg: _Segment | None = None
        self._last_wall: float | None = None  # log time of the last message written
        self._topics: dict[str, Message] = {}  # topic → first message (names its schema)
        self._seg_index = 0
        self._next_retry: float | None = None
        self._closed = False
        self._close_lock = threading.Lock()
        self.events: collections.deque[dict] = collections.deque(maxlen=200)
        self.paths: list[Path] = []
        self.state = "starting"
        self.last_error = ""
        # counters, written by the writer thread only
        self.written = 0
        self.durable = 0
        self.lost = 0
        self.errors = 0
        self.ignored = 0
        self.encode_errors = 0
        self.chunks = 0
        self.fsyncs = 0
        self.bytes = 0
        self._done_bytes = 0
        self._done_durable = 0
        self._done_written = 0
        if not self._open_segment() and strict:
            raise InputError(f"cannot write MCAP log {self.base}: {self.last_error}")
        if start:
            self._start_thread()

    # -- context manager -------------------------------------------------------------------
    def __enter__(self) -> McapLogger:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- segments --------------------------------------------------------------------------
    def _event(self, level: str, code: str, message: str) -> None:
        now = time.time()
        ev = {"level": level, "axis": None, "message": message, "code": code, "wall": now}
        self.events.append(ev)
        # into the log (and, in a Tee, every output) after the current batch, on the log's time
        self.own_event(self._last_wall if self._last_wall is not None else now, level, code, message)
        if self.on_event is not None:
            try:
                self.on_event(ev)
            except Exception as exc:
                log.warning("self.on_event(ev) failed: %s", exc)

    def _open_segment(self) -> bool:
        path = segment_path(self.base, self._seg_index)
        try:
            raw = self._opener(path)
        except OSError as exc:
            self._degrade("mcap.open_failed", f"cannot open MCAP log {path}: {exc.strerror or exc}", exc)
            return False
        self._seg_index += 1
        seg = _Segment(path, raw, self.chunk_size, self.compression)
        try:
            w = seg.writer
            w.start(profile="", library=f"grc-hil {__version__}")
            now_ns = time.time_ns()
            if self.profile_text is not None:
                w.add_attachment(
                    now_ns, now_ns, self.profile_name, "application/yaml", self.profile_text.encode()
                )
            if self.config_text is not None:
                w.add_attachment(
                    now_ns, now_ns, self.config_name, "application/yaml", self.config_text.encode()
                )
            w.add_metadata(
                "grc_hil",
                {
                    "node": self.node,
                    "version": __version__,
                    "segment": str(self._seg_index - 1),
                    "started_unix_ns": str(now_ns),
                    "chunk_size": str(self.chunk_size),
                    "fsync": self.fsync,
                    "profile": self.profile_name if self.profile_text is not None else "",
                    **self.user_metadata,
                },
            )
            for topic, first in self._topics.items():  # every segment declares all channels seen so far
                self._channel(seg, topic, first)
            seg.stream.fsync()
            _fsync_dir(path.parent)
        except OSError as exc:
            self._seg = seg
            self._fail(exc)
            return False
        self._seg = seg
        self.paths.append(path)
        self.state = "ok"
        self._next_retry = None
        return True

    def _channel(self, seg: _Segment, topic: str, msg: Message) -> int:
        """The topic's channel in this segment, declared at its first message (in the
        writer's thread); a state channel's schema names the axis' states, controls and
        integral layers from its AxisInfo (`Message.schema_names`), whatever that message
        carries."""
        cid = seg.channels.get(topic)
        if cid is not None:
            return cid
        names = msg.schema_names()
        sname, schema = channel_schema(msg.kind, *names)
        skey = f"{sname}{names!r}"  # one schema per name and set of declared names
        sid = seg.schemas.get(skey)
        if sid is None:
            sid = seg.writer.register_schema(sname, "jsonschema", json.dumps(schema).encode())
            seg.schemas[skey] = sid
        parts = topic.split("/")  # ['', 'grc', axis, kind] or ['', 'grc', 'loop']
        key = f"grc/{self.node}/{parts[2]}/{parts[3]}" if len(parts) == 4 else f"grc/{self.node}/{parts[2]}"
        cid = seg.writer.register_channel(topic, "json", sid, {"zenoh_key": key, "node": self.node})
        seg.channels[topic] = cid
        self._topics.setdefault(topic, msg)
        return cid

    def _finish_segment(self) -> None:
        seg = self._seg
        if seg is None:
            return
        self._seg = None
        try:
            seg.writer.finish()
            seg.stream.fsync()
            self.fsyncs += 1
            seg.stream.close()
            self._done_bytes += seg.stream.count
            self._done_written += seg.messages
            self._done_durable += seg.messages
        except OSError as exc:
            self._seg = seg
            self._fail(exc)

    def _degrade(self, code: str, message: str, exc: BaseException) -> None:
        self.errors += 1
        self.state = "degraded"
        self.last_error = message
        if self.retry_s is not None:
            self._next_retry = time.monotonic() + self.retry_s
            message += f"; retrying in {self.retry_s:g} s"
        else:
            message += "; logging stopped for this run"
        self._event("error", code, message)

    def _fail(self, exc: OSError) -> None:
        """A write failed: count what the open chunk held, drop the segment, degrade."""
        seg = self._seg
        self._seg = None
        if seg is not None:
            self.lost += seg.messages - seg.in_chunks
            self._done_bytes += seg.stream.count
            self._done_written += seg.in_chunks
            self._done_durable += seg.synced
            try:
                seg.stream.close()
            except OSError:
                pass
        what = "disk full" if exc.errno == errno.ENOSPC else (exc.strerror or str(exc))
        path = seg.path if seg is not None else self.base
        self._degrade(
            "mcap.write_failed",
            f"MCAP write to {path} failed ({what}); completed chunks can be rebuilt with "
            f"`grc-hil recover {path}`",
            exc,
        )

    # -- writer thread ---------------------------------------------------------------------
    def write(self, messages: list[Message]) -> None:
        for msg in messages:
            seg = self._seg
            if seg is not None and seg.messages and self._rotate_due(seg):
                self._finish_segment()  # rotate lazily, so no segment is ever empty
                if self._seg is None and self.state == "ok":
                    self._open_segment()
                seg = self._seg
            if seg is None:
                if not msg.own:  # the sink's own news of trouble is in `events`, not lost data
                    self.lost += 1
                continue
            topic = topic_of(msg.kind, msg.axis)
            if topic is None:
                self.ignored += 1
                continue
            try:
                wall = msg.wall
                self._last_wall = wall
                if msg.kind == "event":
                    data = dumps(to_foxglove_log(msg.payload, self.node, wall))
                else:
                    data = msg.data
            except Exception as exc:
                self.encode_errors += 1
                self.last_handler_error = f"{type(exc).__name__}: {exc}"
                continue
            ns = max(0, int(wall * 1e9))
            before = seg.stream.count
            try:
                cid = self._channel(seg, topic, msg)
                seq = seg.seq[cid]
                seg.seq[cid] = seq + 1
                seg.writer.add_message(cid, ns, data, ns, seq)
                seg.messages += 1
                if seg.stream.count != before:
                    self._chunk_done(seg)
            except OSError as exc:
                self.lost += 1  # this record was in the chunk that failed
                self._fail(exc)
        self._housekeeping()

    def _rotate_due(self, seg: _Segment) -> bool:
        return (self.rotate_bytes is not None and seg.stream.count >= self.rotate_bytes) or (
            self.rotate_seconds is not None and time.monotonic() - seg.opened >= self.rotate_seconds
        )

    def _chunk_done(self, seg: _Segment) -> None:
        seg.in_chunks = seg.messages
        seg.last_chunk = time.monotonic()
        self.chunks += 1
        if self.fsync == "chunk" or (
            self.fsync == "interval" and seg.last_chunk - seg.last_fsync >= self.fsync_interval_s
        ):
            if seg.stream.fsync():
                self.fsyncs += 1
            seg.last_fsync = seg.last_chunk
            seg.synced = seg.in_chunks
        elif self.fsync == "none":
            seg.synced = seg.in_chunks

    def _housekeeping(self) -> None:
        now = time.monotonic()
        seg = self._seg
        if seg is None:
            if self._next_retry is not None and now >= self._next_retry and not self._stop.is_set():
                if self._open_segment():
                    opened = self.paths[-1]
                    self._event("info", "mcap.resumed", f"MCAP logging resumed in {opened}")
            return
        try:
            if seg.messages > seg.in_chunks and now - seg.last_chunk >= self.flush_interval_s:
                seg.writer.flush()  # close the chunk in flight so quiet runs are durable too
                self._chunk_done(seg)
            elif (
                self.fsync == "interval"
                and seg.synced < seg.in_chunks
                and now - seg.last_fsync >= self.fsync_interval_s
            ):
                if seg.stream.fsync():
                    self.fsyncs += 1
                seg.last_fsync = now
                seg.synced = seg.in_chunks
        except OSError as exc:
            self._fail(exc)
            return

    def _idle(self) -> None:
        self._housekeeping()

    def _finish(self) -> None:
        self._finish_segment()
        if self.state == "ok":
            self.state = "closed"

    # -- public ----------------------------------------------------------------------------
    @property
    def counters(self) -> dict[str, Any]:
        seg = self._seg
        cur_bytes = seg.stream.count if seg else 0
        return {
            "state": self.state,
            "offered": self._ring.accepted,
            "dropped": self._ring.drops,
            "queued": len(self._ring),
            "written": self._done_written + (seg.messages if seg else 0),
            "durable": self._done_durable + (seg.synced if seg else 0),
            "lost": self.lost,
            "errors": self.errors,
            "ignored": self.ignored,
            "encode_errors": self.encode_errors + self.handler_errors,
            "chunks": self.chunks,
            "fsyncs": self.fsyncs,
            "segments": len(self.paths),
            "bytes": self._done_bytes + cur_bytes,
            "last_error": self.last_error,
        }

    def close(self) -> None:
        """Drain the hand-off, write the summary of the open segment, fsync, close."""
        with self._close_lock:
            if self._closed:
                return
            self._closed = True
            self._join(timeout=None)


def _fsync_dir(path: Path) -> None:
    try:
        fd = os.open(path, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


# -- recovery --------------------------------------------------------------------------------


def recover(src: str | os.PathLike, dst: str | os.PathLike, chunk_size: int = 256 * 1024) -> dict[str, Any]:
    """Rebuild a valid MCAP file from the complete records of `src` (e.g. after SIGKILL).

    Reads records in order, validating chunk CRCs; everything before the first truncated or
    corrupt record is kept (schemas, channels, attachments, metadata and the messages of every
    complete chunk), the rest - at most the chunk that was being written - is reported as lost.
    The output has a fresh summary and footer. Returns counts and whether `src` was truncated.
    """
    src, dst = Path(src), Path(dst)
    with open_regular(src, "MCAP log") as f:
        magic = f.read(8)
    if dst.exists() and src.resolve() == dst.resolve():
        raise InputError(f"{dst}: the output must differ from the input")
    if magic != b"\x89MCAP0\r\n":
        raise InputError(f"{src}: not an MCAP file (bad magic)")
    result: dict[str, Any] = {
        "input": str(src),
        "output": str(dst),
        "messages": 0,
        "schemas": 0,
        "channels": 0,
        "attachments": 0,
        "metadata": 0,
        "truncated": False,
        "complete": False,
        "error": "",
    }
    schema_map: dict[int, int] = {}
    channel_map: dict[int, int] = {}
    pending_channels: dict[int, Channel] = {}
    tmp = dst.with_name(dst.name + ".part")
    with open_regular(src, "MCAP log") as fin, open(tmp, "wb") as fout:
        w = Writer(fout, chunk_size=chunk_size, compression=CompressionType.LZ4)
        w.start(profile="", library=f"grc-hil {__version__} recover")
        in_summary = False
        try:
            for rec in StreamReader(fin, validate_crcs=True).records:
                if isinstance(rec, Schema):
                    if rec.id not in schema_map and rec.id != 0:
                        schema_map[rec.id] = w.register_schema(rec.name, rec.encoding, rec.data)
                        result["schemas"] += 1
                elif isinstance(rec, Channel):
                    if rec.id not in channel_map:
                        if rec.schema_id != 0 and rec.schema_id not in schema_map:
                            pending_channels[rec.id] = rec
                            continue
                        channel_map[rec.id] = w.register_channel(
                            rec.topic,
                            rec.message_encoding,
                            schema_map.get(rec.schema_id, 0),
                            dict(rec.metadata),
                        )
                        result["channels"] += 1
                elif isinstance(rec, McapMessage):
                    cid = channel_map.get(rec.channel_id)
                    if cid is None:
                        continue  # a message whose channel record was lost cannot be decoded
                    w.add_message(cid, rec.log_time, rec.data, rec.publish_time, rec.sequence)
                    result["messages"] += 1
                elif isinstance(rec, Attachment) and not in_summary:
                    w.add_attachment(rec.create_time, rec.log_time, rec.name, rec.media_type, rec.data)
                    result["attachments"] += 1
                elif isinstance(rec, Metadata) and not in_summary:
                    w.add_metadata(rec.name, dict(rec.metadata))
                    result["metadata"] += 1
                elif type(rec).__name__ == "DataEnd":
                    in_summary = True
                elif type(rec).__name__ == "Footer":
                    result["complete"] = True
        except Exception as exc:  # truncation or corruption: keep what came before
            result["truncated"] = True
            result["error"] = f"{type(exc).__name__}: {exc}"
        w.finish()
        fout.flush()
        os.fsync(fout.fileno())
    os.replace(tmp, dst)
    return result
