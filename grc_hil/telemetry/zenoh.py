"""Telemetry over Zenoh: the loop's records in, JSON publications out; the status queryable.

Publications (`grc/<node>/...`, UTF-8 JSON, encoding application/json; payloads and their
schemas: grc_hil.telemetry.schemas):

    grc/<node>/<axis>/state    schema "grc_hil.state/2"
    grc/<node>/<axis>/command  schema "grc_hil.command/1"
    grc/<node>/loop            schema "grc_hil.runtime.loop/1", plus "telemetry": {"published",
                               "dropped", "queued", "errors"} of this publisher
    grc/<node>/events          schema "grc_hil.event/1"
    grc/<node>/status          queryable, schema "grc_hil.status/1": what the daemon's status
                               callback returns (profile, state, faults, counters) plus
                               "versions" and "telemetry" (publisher and reference counters);
                               with status_view "dashboard" only node, state, faults and each
                               axis's state and fault (`dashboard_view`)
    grc/<node>/alive           liveliness token while the publisher is open
    grc/<node>/reset           queryable, only when the daemon gives a reset handler: a query
                               with an empty payload resets every faulted axis, with
                               {"axis": "<axis>"} that axis; the reply (schema
                               "grc_hil.reset/1") says {"accepted": bool, "text": why}
    grc/<node>/<axis>/reference  input, only for axes whose profile enables it: a JSON number
                               (`0.25`) or an object {"schema": "grc_hil.reference/1",
                               "value": 0.25}; see `RemoteReference`.
"""

from __future__ import annotations

import json
import logging
import platform
import threading
from collections.abc import Callable, Mapping
from typing import Any

from grc_hil import __version__
from grc_hil.config.profile import NAME_RE
from grc_hil.errors import ConfigError
from grc_hil.files import read_text
from grc_hil.inputs.remote import RemoteReference
from grc_hil.telemetry.encoding import dumps, key_of
from grc_hil.telemetry.records import Message, MessageSink
from grc_hil.telemetry.schemas import RESET, STATUS

log = logging.getLogger(__name__)

_NAME = NAME_RE  # the one rule for node, axis and profile names (config.profile)


def check_name(value: Any, what: str, source: str = "telemetry", keypath: str = "") -> str:
    """Node and axis names become key-expression chunks: letters, digits, `_`, `-`, `.`."""
    if not isinstance(value, str) or not _NAME.match(value):
        raise ConfigError(
            source,
            keypath or what,
            f"{what} {value!r} must be letters, digits, '_', '-' or '.' (it is part of a Zenoh key)",
        )
    return value


# -- Zenoh configuration ---------------------------------------------------------------------


def zenoh_config_text(
    mode: str = "peer", listen: list[str] | None = None, connect: list[str] | None = None
) -> str:
    """JSON5 text of a loopback-friendly config: no multicast scouting, no gossip, explicit endpoints."""
    if mode not in ("peer", "client", "router"):
        raise ConfigError("zenoh config", "mode", f"mode {mode!r} must be peer, client or router")
    cfg: dict[str, Any] = {
        "mode": mode,
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
    }
    if listen is not None:
        cfg["listen"] = {"endpoints": list(listen)}
    if connect is not None:
        cfg["connect"] = {"endpoints": list(connect)}
    return json.dumps(cfg)


def load_zenoh_config(config: Any):
    """A `zenoh.Config` from a path to a JSON5 file, JSON5 text, a dict, or a zenoh.Config."""
    import zenoh

    if isinstance(config, zenoh.Config):
        return config
    try:
        if config is None:
            return zenoh.Config()
        if isinstance(config, Mapping):
            return zenoh.Config.from_json5(json.dumps(dict(config)))
        text = str(config)
        if not text.lstrip().startswith("{"):
            read_text(text, "Zenoh config file")  # a regular file of sane size, UTF-8 (no FIFO hang)
            return zenoh.Config.from_file(text)
        return zenoh.Config.from_json5(text)
    except ConfigError:
        raise
    except Exception as exc:  # zenoh reports bad configs as ZError
        src = config if isinstance(config, str) and len(config) < 200 else "zenoh config"
        raise ConfigError(str(src), "", f"invalid Zenoh config: {exc}") from None


def versions() -> dict[str, str]:
    out = {"grc_hil": __version__, "python": platform.python_version()}
    try:
        from importlib.metadata import version

        out["zenoh"] = version("eclipse-zenoh")
    except Exception as exc:
        log.warning("out['zenoh'] = version('eclipse-zenoh') failed: %s", exc)
    return out


STATUS_VIEWS = ("full", "dashboard")
DASHBOARD_AXIS_KEYS = ("state", "fault")


def dashboard_view(body: dict) -> dict:
    """What a dashboard (`grc-hil top`) needs of a status reply: schema, node, overall state,
    faults and each axis's state and fault; no versions, profiles, counters, references or
    timing summary (`telemetry.zenoh.status: dashboard`)."""
    out = {k: body[k] for k in ("schema", "node", "state", "faults") if k in body}
    axes = body.get("axes")
    if isinstance(axes, dict):
        out["axes"] = {
            a: {k: v[k] for k in DASHBOARD_AXIS_KEYS if k in v}
            for a, v in axes.items()
            if isinstance(v, dict)
        }
    return out


class ZenohTelemetry(MessageSink):
    """Publishes the loop's records on Zenoh off the loop's time; status queryable; liveliness
    token.

    >>> tel = ZenohTelemetry("rig1", "tools/zenoh/client.json5", status=daemon.status)
    >>> tel.start(); ...; tel.offer(record)  # loop side, never blocks
    >>> tel.close()

    `status` is a callable returning a JSON-able dict (profile, state, faults, counters); it
    runs in a Zenoh thread on each query. `references` maps axis -> RemoteReference: a
    subscriber on `grc/<node>/<axis>/reference` is declared only for enabled ones.
    `reset` (axis or None → (accepted, text)) answers `grc/<node>/reset` queries; it runs in a
    Zenoh thread and may wait for the loop (the supervisor's reset future).
    `congestion` "block" (default) makes the publisher thread wait for a slow network rather
    than lose samples (the ring absorbs the wait; only a full ring drops, counted); "drop"
    lets Zenoh drop under congestion.
    """

    sink_name = "zenoh"

    def __init__(
        self,
        node: str,
        config: Any = None,
        *,
        status: Callable[[], dict] | None = None,
        references: Mapping[str, RemoteReference] | None = None,
        reset: Callable[[str | None], tuple[bool, str]] | None = None,
        ring_size: int = 65536,
        congestion: str = "block",
        express: bool = False,
        mode: str = "thread",
        status_view: str = "full",
    ):
        super().__init__(check_name(node, "node"), ring_size, name=f"zenoh-{node}", mode=mode)
        self.node = node
        self._config = config
        self._status = status
        self._reset = reset
        self.resets = 0
        self.references = dict(references or {})
        for axis in self.references:
            check_name(axis, "axis")
        if congestion not in ("block", "drop"):
            raise ConfigError("telemetry", "congestion", "must be 'block' or 'drop'")
        self._congestion = congestion
        self._express = express
        if status_view not in STATUS_VIEWS:
            raise ConfigError("telemetry", "zenoh.status", f"must be one of {', '.join(STATUS_VIEWS)}")
        self._status_view = status_view
        self._session: Any = None
        self._pubs: dict[str, Any] = {}
        self._decls: list[Any] = []
        self.published = 0
        self.publish_errors = 0
        self.queries = 0
        self.query_errors = 0
        self._lock = threading.Lock()

    def set_status_provider(self, status: Callable[[], dict]) -> None:
        self._status = status

    def set_reset_handler(self, reset: Callable[[str | None], tuple[bool, str]]) -> None:
        """Answer `grc/<node>/reset` with `reset(axis)` (declared now if the session is open)."""
        first = self._reset is None
        self._reset = reset
        if first and self._session is not None:
            self._decls.append(self._session.declare_queryable(f"grc/{self.node}/reset", self._on_reset))

    def start(self, thread: bool = True) -> ZenohTelemetry:
        """Open the session and declarations; with `thread`, start this sink's consumer (a
        `Tee` output passes False: the Tee's consumer calls `write`)."""
        import zenoh

        cfg = load_zenoh_config(self._config)
        try:
            self._session = zenoh.open(cfg)
        except Exception as exc:
            raise ConfigError("zenoh", "", f"cannot open a Zenoh session: {exc}") from None
        s = self._session
        self._zenoh = zenoh
        self._decls.append(s.liveliness().declare_token(f"grc/{self.node}/alive"))
        self._decls.append(s.declare_queryable(f"grc/{self.node}/status", self._on_query))
        if self._reset is not None:
            self._decls.append(s.declare_queryable(f"grc/{self.node}/reset", self._on_reset))
        for axis, ref in self.references.items():
            if ref.config.enabled:
                key = f"grc/{self.node}/{axis}/reference"
                self._decls.append(s.declare_subscriber(key, self._make_ref_cb(ref)))
        if thread:
            self._start_thread()
        return self

    def __enter__(self) -> ZenohTelemetry:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.close()

    @staticmethod
    def _make_ref_cb(ref: RemoteReference):
        def cb(sample) -> None:
            try:
                ref.feed(sample.payload.to_bytes())
            except Exception:
                ref.garbage += 1

        return cb

    def _publisher(self, key: str):
        pub = self._pubs.get(key)
        if pub is None:
            z = self._zenoh
            cc = z.CongestionControl.BLOCK if self._congestion == "block" else z.CongestionControl.DROP
            pub = self._session.declare_publisher(
                key, encoding=z.Encoding.APPLICATION_JSON, congestion_control=cc, express=self._express
            )
            self._pubs[key] = pub
        return pub

    def write(self, messages: list[Message]) -> None:
        node = self.node
        for m in messages:
            try:
                key = key_of(m.kind, node, m.axis)
                if key is None:
                    continue
                if m.kind == "loop":
                    data = dumps({**m.payload, "telemetry": self._own_counters()})
                else:
                    data = m.data
                self._publisher(key).put(data)
                self.published += 1
            except Exception as exc:
                self.publish_errors += 1
                self.last_handler_error = f"{type(exc).__name__}: {exc}"

    def _own_counters(self) -> dict[str, int]:
        return {
            "published": self.published,
            "dropped": self._ring.drops,
            "queued": len(self._ring),
            "errors": self.publish_errors,
        }

    def _on_query(self, query) -> None:
        self.queries += 1
        try:
            body = dict(self._status() if self._status else {})
            body["schema"] = STATUS
            body["node"] = self.node
            body.setdefault("versions", versions())
            body["telemetry"] = {
                **self._own_counters(),
                "references": {a: r.counters for a, r in self.references.items()},
            }
            if self._status_view == "dashboard":
                body = dashboard_view(body)
            query.reply(
                f"grc/{self.node}/status", dumps(body), encoding=self._zenoh.Encoding.APPLICATION_JSON
            )
        except Exception as exc:
            self.query_errors += 1
            try:
                query.reply_err(dumps({"error": f"{type(exc).__name__}: {exc}"}))
            except Exception as exc:
                log.warning("status error reply failed: %s", exc)

    def _on_reset(self, query) -> None:
        """A reset request: `{"axis": name}` or nothing (every faulted axis)."""
        self.resets += 1
        axis = None
        try:
            raw = query.payload.to_bytes() if query.payload is not None else b""
            if raw.strip():
                body = json.loads(raw)
                axis = body.get("axis") if isinstance(body, dict) else None
                if axis is not None and not isinstance(axis, str):
                    raise ValueError("axis must be a string")
            assert self._reset is not None
            ok, text = self._reset(axis)
        except Exception as exc:
            ok, text = False, f"bad reset request: {type(exc).__name__}: {exc}"
        try:
            query.reply(
                f"grc/{self.node}/reset",
                dumps(
                    {
                        "schema": RESET,
                        "node": self.node,
                        "axis": axis if isinstance(axis, str) else None,  # not what a bad request sent
                        "accepted": bool(ok),
                        "text": text,
                    }
                ),
                encoding=self._zenoh.Encoding.APPLICATION_JSON,
            )
        except Exception as exc:
            log.warning("reset reply failed: %s", exc)

    @property
    def counters(self) -> dict[str, Any]:
        return {
            **self._own_counters(),
            "queries": self.queries,
            "query_errors": self.query_errors,
            "handler_errors": self.handler_errors,
        }

    def close(self) -> None:
        with self._lock:
            self._join()
            for d in reversed(self._decls):
                try:
                    d.undeclare()
                except Exception as exc:
                    log.warning("d.undeclare() failed: %s", exc)
            self._decls.clear()
            for p in self._pubs.values():
                try:
                    p.undeclare()
                except Exception as exc:
                    log.warning("p.undeclare() failed: %s", exc)
            self._pubs.clear()
            if self._session is not None:
                try:
                    self._session.close()
                except Exception as exc:
                    log.warning("self._session.close() failed: %s", exc)
                self._session = None


def query_status(session, node: str = "*", timeout: float = 2.0) -> dict[str, dict]:
    """Ask `grc/<node>/status` and return {node: status dict}; unparsable replies are skipped."""
    out: dict[str, dict] = {}
    for reply in session.get(f"grc/{node}/status", timeout=timeout):
        ok = getattr(reply, "ok", None)
        if ok is None:
            continue
        try:
            body = json.loads(ok.payload.to_bytes())
        except ValueError:
            continue
        out[str(body.get("node", ok.key_expr))] = body
    return out


def request_reset(session, node: str, axis: str | None = None, timeout: float = 5.0) -> dict | None:
    """Ask `grc/<node>/reset` (every faulted axis, or `axis`); the reply dict or None when
    nobody answered (no such node, no reset queryable, or not allowed to ask)."""
    payload = json.dumps({"axis": axis}) if axis is not None else ""
    for reply in session.get(f"grc/{node}/reset", payload=payload, timeout=timeout):
        ok = getattr(reply, "ok", None)
        if ok is None:
            continue
        try:
            body = json.loads(ok.payload.to_bytes())
        except ValueError:
            continue
        if isinstance(body, dict):
            return body
    return None
