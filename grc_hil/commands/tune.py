"""grc-hil tune PROFILE --controller pid|mfac|bsmc: the stated tuning search of a baseline."""

from __future__ import annotations

import json
import os

from grc_hil.commands._args import seed
from grc_hil.config.profile import load_profile
from grc_hil.errors import InputError

NAME = "tune"
HELP = (
    "tune a baseline controller (PID, MFAC, BSMC) by the documented seeded search on a "
    "trajectory other than the reported one; prints a controllers: YAML block"
)


def add_arguments(p):
    p.add_argument("profile", help="profile file or shipped profile name")
    p.add_argument(
        "--controller",
        required=True,
        choices=("pid", "mfac", "bsmc"),
        help="the baseline to tune (GRC keeps the paper's gains)",
    )
    p.add_argument(
        "--budget", type=int, default=60, help="number of simulations the search may run (default 60)"
    )
    p.add_argument(
        "--seed", type=seed, default=0, help="seed of the search and of the sensor noise (default 0)"
    )
    p.add_argument("--json", action="store_true", help="print one JSON object")
    p.add_argument(
        "--progress",
        action="store_true",
        help="progress with an ETA on stderr even when it is not a terminal (always shown on one)",
    )


def run(args):
    from grc_hil.analysis import tune
    from grc_hil.control.baseline import TuningError

    if args.budget < 1:
        raise InputError(f"--budget must be ≥ 1, got {args.budget}")
    profile = load_profile(args.profile)
    stem = os.path.splitext(os.path.basename(profile.source))[0]
    command = f"grc-hil tune {stem} --controller {args.controller} --budget {args.budget} --seed {args.seed}"

    from grc_hil.analysis.progress import Progress

    prog = Progress.for_command(args.budget, "tune", force=args.progress, unit="evaluations")

    def log(i, cost, tuning):
        prog.done = float(i)
        prog.show(f"last cost {cost:.4g}")

    prog.show("starting", force=True)
    try:
        res = tune.search(profile, args.controller, budget=args.budget, seed=args.seed, log=log)
    except TuningError as exc:
        raise exc.with_source(profile.source) from None
    finally:
        prog.close()
    text = tune.result_yaml(res, command)
    if args.json:
        print(
            json.dumps(
                {
                    "profile": profile.name,
                    "controller": args.controller,
                    "tuning": res.tuning,
                    "cost": res.cost,
                    "start_cost": res.start_cost,
                    "evaluations": res.evaluations,
                    "seed": res.seed,
                    "reference": res.reference,
                    "duration_s": res.duration,
                    "metrics": {k: v for k, v in res.metrics.items()},
                    "command": command,
                }
            )
        )
    else:
        print(text, end="")
    return 0
