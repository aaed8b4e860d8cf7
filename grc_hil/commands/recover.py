"""`grc-hil recover FILE [-o OUT]`: rebuild a valid MCAP file from a killed run's completed chunks."""

from __future__ import annotations

import json
from pathlib import Path

from grc_hil.errors import InputError
from grc_hil.files import check_output

NAME = "recover"
HELP = "rebuild a valid MCAP file (summary, footer) from the completed chunks of a truncated log"


def add_arguments(p) -> None:
    p.add_argument("file", help="MCAP file left by a crashed or killed run")
    p.add_argument("-o", "--out", help="output file (default: FILE with .recovered.mcap)")
    p.add_argument("--force", action="store_true", help="overwrite OUT if it exists")
    p.add_argument("--json", action="store_true", help="print one JSON object with the counts")


def run(args) -> int:
    from grc_hil.telemetry.mcap import recover

    src = Path(args.file)
    out = Path(args.out) if args.out else src.with_name(src.stem + ".recovered.mcap")
    if out.exists() and out.resolve() == src.resolve():
        raise InputError(f"{out}: the output must differ from the input")
    check_output(out, "recovered MCAP", overwrite=args.force)
    res = recover(src, out)
    if args.json:
        print(json.dumps(res))
    else:
        state = "truncated" if res["truncated"] else ("complete" if res["complete"] else "no footer")
        print(
            f"{src}: {state}; wrote {out}: {res['messages']} messages, {res['channels']} channels, "
            f"{res['attachments']} attachments, {res['metadata']} metadata records"
        )
    return 0
