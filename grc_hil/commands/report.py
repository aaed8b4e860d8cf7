"""`grc-hil report FILE.mcap [FILE ...] --out DIR`: plots and a markdown summary of a run."""

from __future__ import annotations

import json
import math

from grc_hil.files import check_output

NAME = "report"
HELP = "plots (PNG) and a markdown summary of a run from its MCAP log"


def add_arguments(p) -> None:
    p.add_argument(
        "files", nargs="+", metavar="FILE.mcap", help="MCAP log (several for rotated segments, in order)"
    )
    p.add_argument(
        "--out", "-o", required=True, metavar="DIR", help="output directory for PNGs and summary.md"
    )
    p.add_argument("--json", action="store_true", help="print the summary as one JSON object")


def _clean(v):
    if isinstance(v, float) and not math.isfinite(v):
        return None
    if isinstance(v, dict):
        return {k: _clean(x) for k, x in v.items()}
    if isinstance(v, list):
        return [_clean(x) for x in v]
    return v


def run(args) -> int:
    from grc_hil.analysis.mpl import require

    require("grc-hil report")
    from grc_hil.analysis.report import write_report

    check_output(args.out, "--out", directory=True)
    summ = write_report(args.files, args.out)
    if args.json:
        print(json.dumps(_clean(summ)))
    else:
        print(f"wrote {len(summ['files'])} files to {args.out} (summary.md)")
    return 0
