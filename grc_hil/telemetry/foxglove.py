"""Opt-in live view: a Foxglove WebSocket server (foxglove-sdk) serving the MCAP channels.

Same topics, schemas and messages as the MCAP log (`/grc/<axis>/state`, `/grc/<axis>/command`,
`/grc/loop`, `/grc/events` as foxglove.Log), so a layout made on a recorded file works live.
Open Foxglove, "Open connection", `ws://127.0.0.1:8765`. Needs the optional extra:
`pip install 'grc-hil[foxglove]'`. The server binds 127.0.0.1 unless told otherwise.
"""

from __future__ import annotations

import json
import logging
from collections.abc import Iterable
from typing import Any

from grc_hil.errors import InputError
from grc_hil.telemetry.encoding import dumps, to_foxglove_log, topic_of
from grc_hil.telemetry.records import Message, MessageSink
from grc_hil.telemetry.schemas import channel_schema

log = logging.getLogger(__name__)


def _import_foxglove():
    try:
        import foxglove
    except ImportError:
        raise InputError(
            "the live Foxglove view needs the optional extra: pip install 'grc-hil[foxglove]' "
            "(package foxglove-sdk)"
        ) from None
    return foxglove


def _kind_of(topic: str) -> str:
    if topic == "/grc/events":
        return "event"
    if topic == "/grc/loop":
        return "loop"
    return "state" if topic.endswith("/state") else "command"


class FoxgloveLive(MessageSink):
    """A sink that forwards records to a Foxglove WebSocket server from its own thread.

    `axes` pre-declares the per-axis channels so clients see them before the first message;
    channels of other axes appear when their first record arrives. When the loop's START
    record arrives (before its first cycle), each axis' state channel is declared again,
    once, with a schema that names its states, controls and integral layers (from its
    ControlSpec and controller), as the MCAP log's: a plot tool offers `chi_hat.u0` and
    `chi_hat.ui4` live too. This runs in the sink's thread, never in the loop's.
    """

    sink_name = "foxglove"

    def __init__(
        self,
        node: str = "local",
        host: str = "127.0.0.1",
        port: int = 8765,
        axes: Iterable[str] = (),
        ring_size: int = 1 << 15,
        mode: str = "thread",
        start: bool = True,
    ):
        fg = _import_foxglove()
        super().__init__(node, ring_size, name=f"foxglove-{node}", mode=mode)
        self._fg = fg
        self.node = node
        self._ctx = fg.Context()
        self._channels: dict[str, Any] = {}
        self._names: dict[str, tuple] = {}  # topic → the names its schema declares
        self._named: Any = None  # the START infos the state channels were named from
        self.forwarded = 0
        try:
            self.server = fg.start_server(name=f"grc-hil {node}", host=host, port=port, context=self._ctx)
        except Exception as exc:
            raise InputError(f"cannot start the Foxglove WebSocket server on {host}:{port}: {exc}") from None
        for topic in ["/grc/loop", "/grc/events"] + [
            f"/grc/{a}/{k}" for a in axes for k in ("state", "command")
        ]:
            self._channel(topic)
        if start:
            self._start_thread()

    @property
    def port(self) -> int:
        return int(self.server.port)

    def _channel(self, topic: str, msg: Message | None = None, names: tuple | None = None):
        ch = self._channels.get(topic)
        if ch is None:
            if names is None:
                names = msg.schema_names() if msg is not None else ((), (), ())
            self._names[topic] = names
            name, schema = channel_schema(_kind_of(topic), *names)
            ch = self._fg.Channel(
                topic,
                schema=self._fg.Schema(name=name, encoding="jsonschema", data=json.dumps(schema).encode()),
                message_encoding="json",
                context=self._ctx,
            )
            self._channels[topic] = ch
        return ch

    def _name_state_channels(self, infos) -> None:
        """Each axis' state channel with a schema naming the axis' states, controls and
        integral layers (a START record's AxisInfo); a channel declared without them (at
        construction) is closed and declared again, so clients get its new schema."""
        for info in infos:
            names = (info.state_names, info.u_names, info.layer_names)
            if not any(names):
                continue
            topic = topic_of("state", info.name)
            assert topic is not None
            if self._names.get(topic) == names:
                continue
            old = self._channels.pop(topic, None)
            if old is not None:
                try:
                    old.close()
                except Exception as exc:
                    log.warning("closing the Foxglove channel %s failed: %s", topic, exc)
            self._channel(topic, names=names)

    def write(self, messages: list[Message]) -> None:
        infos = self.decoder.infos
        if infos is not self._named:  # a START record was decoded
            self._named = infos
            self._name_state_channels(infos)
        for m in messages:
            topic = topic_of(m.kind, m.axis)
            if topic is None:
                continue
            wall = m.wall
            data = dumps(to_foxglove_log(m.payload, self.node, wall)) if m.kind == "event" else m.data
            self._channel(topic, m).log(data, log_time=max(0, int(wall * 1e9)))
            self.forwarded += 1

    @property
    def counters(self) -> dict[str, Any]:
        return {
            "forwarded": self.forwarded,
            "dropped": self._ring.drops,
            "queued": len(self._ring),
            "errors": self.handler_errors,
        }

    def close(self) -> None:
        self._join()
        try:
            self.server.stop()
        except Exception as exc:
            log.warning("self.server.stop() failed: %s", exc)
