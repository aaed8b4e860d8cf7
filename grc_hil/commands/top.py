"""`grc-hil top`: live terminal dashboard of the daemons on a Zenoh network."""

from __future__ import annotations

from grc_hil.errors import InputError

NAME = "top"
HELP = (
    "terminal dashboard over Zenoh: per-axis state and fault reason, errors and commands with "
    "sparklines, loop timing; keys q quit, r reset faulted axes, f filter"
)


def add_arguments(p) -> None:
    g = p.add_mutually_exclusive_group()
    g.add_argument(
        "--zenoh-config", metavar="FILE", help="Zenoh JSON5 config (e.g. tools/zenoh/client.json5)"
    )
    g.add_argument(
        "--connect",
        metavar="ENDPOINT",
        action="append",
        help="connect as a peer to ENDPOINT (e.g. tcp/127.0.0.1:7447); no scouting",
    )
    p.add_argument("--node", default="*", help="only this node (default: all)")
    p.add_argument("--once", action="store_true", help="print one snapshot and exit (exit 1 if nothing seen)")
    p.add_argument(
        "--wait", type=float, default=3.0, help="with --once: seconds to wait for data (default 3)"
    )
    p.add_argument("--interval", type=float, default=0.5, help="redraw period, s (default 0.5)")


def run(args) -> int:
    from grc_hil.analysis.top import run_top
    from grc_hil.telemetry.zenoh import check_name, zenoh_config_text

    if args.node != "*":
        check_name(args.node, "node", "command line", "--node")
    if args.wait <= 0 or args.interval <= 0:
        raise InputError("--wait and --interval must be > 0")
    if args.connect:
        for ep in args.connect:
            if "/" not in ep:
                raise InputError(f"--connect {ep!r}: expected an endpoint like tcp/127.0.0.1:7447")
        cfg = zenoh_config_text("peer", listen=[], connect=args.connect)
    elif args.zenoh_config:
        cfg = args.zenoh_config
    else:
        raise InputError("give --connect ENDPOINT or --zenoh-config FILE (no scouting by default)")
    return run_top(cfg, node=args.node, once=args.once, wait=args.wait, interval=args.interval)
