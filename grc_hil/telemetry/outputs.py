"""The daemon's telemetry and logs, from its config: MCAP (`logging:` or `--mcap`), Zenoh
and the Foxglove live view (`telemetry:`), all fed the loop's records through one `Tee`
(one ring, one decoder, working in the loop's idle windows), and a CAN trace of every
frame (`--can-log`). `open_outputs` returns them as the `DaemonOutputs` that
grc_hil.runtime.daemon.build takes.
"""

from __future__ import annotations

import logging
import os
import time
from collections.abc import Callable
from typing import Any

from grc_hil.errors import ConfigError, InputError
from grc_hil.files import check_output

log = logging.getLogger(__name__)


def mcap_path(target: str, node: str, strict: bool = False) -> str:
    """The MCAP file of this run: `target` itself, or a new file in the directory `target`.

    `strict` (--mcap on the command line): a directory that does not exist is a one-line
    error before anything runs. From the config, a directory that cannot be made degrades
    logging (the logger's open fails, an event says so), never the loop."""
    if target.endswith(".mcap"):
        if strict:
            return check_output(target, "--mcap")
        return target
    if strict:
        check_output(target, "--mcap (a log directory)", directory=True)
    try:
        os.makedirs(target, exist_ok=True)
    except OSError as exc:
        if strict:
            raise InputError(f"--mcap {target}: cannot make the directory: {exc.strerror}") from None
        log.warning("logging.mcap %s: cannot make the directory: %s", target, exc.strerror)
    return os.path.join(target, f"{node}-{time.strftime('%Y%m%d-%H%M%S')}.mcap")


def status_view(z, cfg) -> str:
    """`telemetry.zenoh.status`: full (default) or dashboard (grc_hil.telemetry.zenoh.dashboard_view)."""
    view = z.get("status", "full") if isinstance(z, dict) else "full"
    if view not in ("full", "dashboard"):
        raise ConfigError(cfg.source, "telemetry.zenoh.status", f"expected full or dashboard, got {view!r}")
    return view


def zenoh_config(z, cfg):
    """`telemetry.zenoh` of the config as what ZenohTelemetry takes: a config file (relative
    to the daemon config), or the short form {mode, listen, connect} as config text."""
    from grc_hil.telemetry.zenoh import zenoh_config_text

    if isinstance(z, dict):
        z = {k: v for k, v in z.items() if k != "status"}
    if isinstance(z, dict) and "config" in z:
        z = z["config"]
    if isinstance(z, str):
        return z if os.path.isabs(z) else os.path.join(os.path.dirname(os.path.abspath(cfg.source)), z)
    if isinstance(z, dict) and set(z) <= {"mode", "listen", "connect"}:
        # the short form: loopback-friendly, no scouting, explicit endpoints
        return zenoh_config_text(z.get("mode", "peer"), z.get("listen"), z.get("connect"))
    return z


def _retention(lg: dict, target: str, logger):
    """`logging.max_total_mb` / `max_age_days` on the MCAP directory: pruned now, then every
    minute in a thread of its own, oldest files first, never the segment being written."""
    mb, days = lg.get("max_total_mb"), lg.get("max_age_days")
    if (mb is None and days is None) or target.endswith(".mcap"):
        return None
    from grc_hil.telemetry.retention import LogRetention

    keep = LogRetention(
        target,
        max_bytes=mb * 1e6 if mb is not None else None,
        max_age_s=days * 86400.0 if days is not None else None,
        protect=lambda: [*logger.paths[-1:], logger.base],
    )
    keep.prune()
    log.info(
        "log retention in %s: %s%s%s, oldest first",
        target,
        f"at most {mb:g} MB" if mb is not None else "",
        " and " if mb is not None and days is not None else "",
        f"at most {days:g} days old" if days is not None else "",
    )
    return keep.start()


class Outputs:
    """The daemon's outputs (a grc_hil.runtime.daemon.DaemonOutputs): the CAN trace from
    `open_outputs`, the record outputs from `connect` (once the axes' remote references
    exist: the Zenoh subscriber feeds them)."""

    def __init__(self, cfg, mcap: str | None = None):
        self.cfg = cfg
        self.mcap = mcap  # --mcap: overrides logging.mcap, and a bad path is an error
        self.outputs: list = []  # MCAP logger, Zenoh, Foxglove: the Tee's consumers
        self.trace_file: Any = None  # CanTrace
        self.zenoh: Any = None  # ZenohTelemetry
        self.tee: Any = None  # the Tee feeding every output
        self.retention: Any = None  # LogRetention of the MCAP directory

    @property
    def trace(self) -> Callable | None:
        return self.trace_file.offer if self.trace_file is not None else None

    def connect(self, references: dict) -> list:
        """Open MCAP, Zenoh and Foxglove as the config asks; the loop's sinks (the one Tee
        feeding them all, or none). `references`: axis → RemoteReference."""
        from grc_hil.telemetry.records import open_telemetry

        cfg, mcap = self.cfg, self.mcap
        target = mcap or (cfg.logging or {}).get("mcap")
        if target:
            from grc_hil.telemetry.mcap import McapLogger
            from grc_hil.telemetry.runmeta import run_metadata

            def on_event(ev):
                # the writer's own trouble (it also goes into every telemetry output)
                log.warning("logging: %s (%s)", ev.get("message"), ev.get("code"))

            lg = cfg.logging or {}
            rot = lg.get("rotate_mb")
            logger = McapLogger(
                mcap_path(target, cfg.node, strict=mcap is not None),
                node=cfg.node,
                config_text=cfg.text,
                config_name=os.path.basename(cfg.source),
                profile_text="\n---\n".join(a.profile.text for a in cfg.axes),
                rotate_bytes=int(rot * 1e6) if rot else None,
                rotate_seconds=lg.get("rotate_s"),
                fsync=lg.get("fsync", "chunk"),
                on_event=on_event,
                strict=mcap is not None,
                start=False,
                metadata=run_metadata(
                    "run", [(a.name, a.profile, a.controller, a.bus) for a in cfg.axes], config=cfg.source
                ),
            )
            self.outputs.append(logger)
            log.info("MCAP log: %s", logger.base)
            self.retention = _retention(lg, target, logger)
        tel = cfg.telemetry or {}
        if tel.get("zenoh") is not None:
            from grc_hil.telemetry.zenoh import ZenohTelemetry

            self.zenoh = ZenohTelemetry(
                cfg.node,
                zenoh_config(tel["zenoh"], cfg),
                references=references,
                status_view=status_view(tel["zenoh"], cfg),
            )
            self.outputs.append(self.zenoh.start(thread=False))
        fg = tel.get("foxglove") or {}
        if fg.get("enabled", False):
            from grc_hil.telemetry.foxglove import FoxgloveLive

            live = FoxgloveLive(
                cfg.node,
                host=fg.get("host", "127.0.0.1"),
                port=fg.get("port", 8765),
                axes=[a.name for a in cfg.axes],
                start=False,
            )
            log.info("foxglove live view on ws://%s:%d", fg.get("host", "127.0.0.1"), live.port)
            self.outputs.append(live)
        self.tee = open_telemetry(self.outputs, cfg.node, mode="gated")
        return [self.tee] if self.tee else []

    def counters(self) -> dict:
        return dict(self.tee.counters) if self.tee is not None else {}

    def attach(self, status, reset) -> None:
        """The Zenoh status reply and reset request (queryables) of this daemon."""
        if self.zenoh is not None:
            self.zenoh.set_status_provider(lambda: status(self.counters()))
            self.zenoh.set_reset_handler(reset)

    def written(self) -> list[str]:
        """Where the logs went, one line each: `mcap: FILE[, FILE...]`, `can-log: FILE (N
        frames, M dropped)`. Read after the loop (which closed the MCAP logger)."""
        from grc_hil.telemetry.mcap import McapLogger

        lines = []
        for out in self.outputs:
            if isinstance(out, McapLogger):
                paths = ", ".join(str(p) for p in out.paths) or f"{out.base} (not written: {out.last_error})"
                lines.append(f"mcap: {paths}")
        t = self.trace_file
        if t is not None:
            lines.append(f"can-log: {t.path} ({t.frames} frames, {t.dropped} dropped)")
        return lines

    def finish(self) -> None:
        """After the loop (which closed the Tee and through it every output): the trace and
        the log retention."""
        if self.trace_file is not None:
            self.trace_file.close()
        if self.retention is not None:
            self.retention.close()

    def close(self) -> None:
        """Release everything, when the loop never ran (a failed build)."""
        for s in self.outputs if self.tee is None else [self.tee]:
            try:
                s.close()
            except Exception as exc:
                log.warning("closing %s failed: %s", type(s).__name__, exc)
        try:
            self.finish()
        except Exception as exc:
            log.warning("closing the CAN trace failed: %s", exc)


def open_outputs(cfg, mcap: str | None = None, can_log: str | None = None) -> Outputs:
    """The outputs a DaemonConfig asks for; `mcap` (--mcap) overrides `logging.mcap`,
    `can_log` (--can-log) adds a CAN trace (opened now: the buses feed it from their first
    frame; the rest opens in `Outputs.connect`)."""
    out = Outputs(cfg, mcap)
    if mcap is not None:
        mcap_path(mcap, cfg.node, strict=True)  # a bad --mcap is an error before anything opens
    if can_log:
        from grc_hil.telemetry.cantrace import CanTrace

        out.trace_file = CanTrace(can_log)
    return out
