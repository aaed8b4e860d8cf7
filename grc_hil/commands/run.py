"""grc-hil run CONFIG: the loop daemon (the systemd service's ExecStart); the daemon itself
is grc_hil.runtime.daemon, its outputs grc_hil.telemetry.outputs."""

from __future__ import annotations

import json
import logging
import sys

from grc_hil.errors import InputError

log = logging.getLogger(__name__)

NAME = "run"
HELP = "run the loop daemon: one or more axes, read → update → write → publish"


def add_arguments(p):
    p.add_argument("config", help="daemon config (YAML), e.g. /etc/grc-hil/grc-hil.yaml")
    p.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    p.add_argument("--mcap", metavar="FILE", help="log to this MCAP file (overrides logging.mcap)")
    p.add_argument(
        "--can-log",
        metavar="FILE",
        help="write every CAN frame of every axis to a trace; the suffix picks the format: "
        ".blf .asc .log (candump) .csv .trc .mf4",
    )
    p.add_argument("--json", action="store_true", help="print one JSON summary at the end")
    p.add_argument("--log-level", default="info", choices=["debug", "info", "warning", "error"])


def build(cfg, mcap=None, can_log=None):
    """The daemon of a config with its outputs (tests call this too): MCAP (`mcap` overrides
    `logging.mcap`), Zenoh, Foxglove and the CAN trace (`can_log`)."""
    from grc_hil.runtime.daemon import build as build_daemon
    from grc_hil.telemetry.outputs import open_outputs

    return build_daemon(cfg, open_outputs(cfg, mcap=mcap, can_log=can_log))


def run(args):
    from grc_hil.config.daemon import config_warnings, load_config
    from grc_hil.runtime import logsetup
    from grc_hil.runtime.daemon import settings

    logsetup.setup("grc-hil run", args.log_level)
    if args.duration is not None and not args.duration > 0:
        raise InputError(f"--duration must be > 0, got {args.duration:g}")
    cfg = load_config(args.config)
    _, lcfg = settings(cfg)
    for line in config_warnings(cfg, lcfg.rate_hz):
        log.warning("%s", line)
    d = build(cfg, args.mcap, args.can_log)

    def report(line):
        prio = 4 if line.startswith("warning") else 6
        print(logsetup.journal_line(f"grc-hil run: realtime: {line}", prio), file=sys.stderr)

    code = d.run(args.duration, report=report)
    for line in d.outputs.written() if d.outputs is not None else ():
        print(logsetup.journal_line(f"grc-hil run: {line}"), file=sys.stderr)
    if args.json:
        print(json.dumps(d.loop.summary(), default=str))
    else:
        print(logsetup.journal_line(d.loop.status_line()))
    return code
