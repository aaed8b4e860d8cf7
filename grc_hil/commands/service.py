"""grc-hil service install|uninstall: the daemon as a systemd service, in its own environment."""

from __future__ import annotations

import sys

from grc_hil.errors import InputError

NAME = "service"
HELP = "install the daemon as a systemd service (a virtual environment, units, config, docs), or remove it"


def add_arguments(p):
    sub = p.add_subparsers(dest="action", metavar="ACTION", required=True)
    i = sub.add_parser("install", help="create the environment and write the units, config and docs")
    i.add_argument("--root", default="/", metavar="DIR", help="install into this staging tree (packaging)")
    i.add_argument(
        "--venv", default="/opt/grc-hil", metavar="DIR", help="the environment (default /opt/grc-hil)"
    )
    i.add_argument(
        "--config",
        metavar="FILE",
        help="daemon config to install as /etc/grc-hil/grc-hil.yaml (default: the example); "
        "its SocketCAN interfaces get .network files",
    )
    i.add_argument(
        "--package",
        metavar="SPEC",
        help="what pip installs (default: this checkout, else grc-hil==VERSION)",
    )
    i.add_argument(
        "--system-site-packages",
        action="store_true",
        help="let the environment use the distribution's Python packages (e.g. python3-numpy)",
    )
    i.add_argument(
        "--no-deps", action="store_true", help="pip install --no-deps (dependencies already there)"
    )
    u = sub.add_parser("uninstall", help="remove what install wrote (an edited config stays)")
    u.add_argument("--root", default="/", metavar="DIR")
    u.add_argument("--venv", default="/opt/grc-hil", metavar="DIR")


def run(args):
    import os

    from grc_hil.commands import _deploy

    if args.root == "/" and hasattr(os, "geteuid") and os.geteuid() != 0:
        raise InputError(
            "service install/uninstall writes to /etc and /opt: run it as root, or give --root DIR"
        )
    log = lambda msg: print(msg, file=sys.stderr)
    if args.action == "install":
        _deploy.install(
            args.root,
            args.venv,
            args.config,
            package=args.package,
            system_site_packages=args.system_site_packages,
            no_deps=args.no_deps,
            log=log,
        )
    else:
        _deploy.uninstall(args.root, args.venv, log=log)
    return 0
