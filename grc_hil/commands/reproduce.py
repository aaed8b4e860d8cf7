"""grc-hil reproduce: the paper's two experiments, robustness runs and the claim checks."""

from __future__ import annotations

import json
import os
import sys

from grc_hil.errors import InputError
from grc_hil.files import check_output

NAME = "reproduce"
HELP = (
    "run Experiment 1 (GRC vs PID, PMSM EDA) and Experiment 2 (GRC vs PID vs MFAC vs "
    "BSMC, hydraulic wheel motor) with robustness runs; write results.md, results.json "
    "and figures"
)


def add_arguments(p):
    p.add_argument("--out", default="results", help="output folder (default ./results)")
    p.add_argument(
        "--quick", action="store_true", help="shortened runs and 2 robustness seeds (under a minute)"
    )
    p.add_argument("--seeds", type=int, default=None, help="robustness seeds (default 8, or 2 with --quick)")
    p.add_argument(
        "--jobs",
        type=int,
        default=min(2, os.cpu_count() or 1),
        help="simulations run in parallel (default: up to 2)",
    )
    p.add_argument("--only", choices=("exp1", "exp2"), help="run one experiment only")
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--harness",
        type=int,
        default=None,
        metavar="N",
        help="robustness harness over every shipped profile with N seeded plants each "
        "(default 32, with an adversarial search; off under --quick unless given, and then without the search; 0: off)",
    )
    p.add_argument(
        "--progress",
        action="store_true",
        help="progress with an ETA on stderr even when it is not a terminal (always shown on one)",
    )


def run(args):
    from grc_hil.analysis import reproduce as rp

    if args.seeds is not None and args.seeds < 1:
        raise InputError(f"--seeds must be ≥ 1, got {args.seeds}")
    if args.jobs < 1:
        raise InputError(f"--jobs must be ≥ 1, got {args.jobs}")
    from grc_hil.analysis.mpl import require

    require("grc-hil reproduce (its figures)")
    n_h = args.harness if args.harness is not None else (0 if args.quick else 32)
    if n_h < 0:
        raise InputError(f"--harness must be ≥ 0, got {n_h}")
    exps = tuple(e for e in rp.EXPERIMENTS if args.only in (None, e.key))
    command = (
        "grc-hil reproduce"
        + (" --quick" if args.quick else "")
        + (f" --seeds {args.seeds}" if args.seeds is not None else "")
        + (f" --only {args.only}" if args.only else "")
    )
    check_output(args.out, "--out", directory=True)
    try:
        os.makedirs(args.out, exist_ok=True)
    except OSError as exc:
        raise InputError(f"--out {args.out}: cannot create the directory: {exc.strerror}") from None
    from grc_hil.analysis.progress import Progress

    total = rp.total_simulated_s(quick=args.quick, seeds=args.seeds, experiments=exps)
    prog = Progress.for_command(total, "reproduce", force=args.progress, unit="s simulated")
    prog.show("starting", force=True)
    try:
        results = rp.run_all(
            quick=args.quick,
            seeds=args.seeds,
            jobs=args.jobs,
            experiments=exps,
            mcap_dir=args.out,
            progress=prog.advance,
        )
    finally:
        prog.close()
    if n_h:
        from grc_hil.analysis import robustness

        search = not args.quick
        results["harness"] = robustness.harness_all(n=n_h, search=search, jobs=args.jobs)
        results["meta"]["harness"] = {"plants": n_h, "search": search}
        command += f" --harness {n_h}" if args.harness is not None else ""
    files = rp.write_results(results, args.out, command)
    if args.json:
        view = rp.json_view(results)
        view["files"] = files
        print(json.dumps(rp.jsonable(view)))
        return 0
    for c in results["claims"]:
        print(f"{c['experiment']}: {c['claim']}: {c['verdict']}")
    print(f"wrote {', '.join(files)}", file=sys.stderr)
    return 0
