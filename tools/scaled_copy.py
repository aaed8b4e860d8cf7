"""A shipped profile as another actuator size: its plant parameters scaled, nothing else.

    python tools/scaled_copy.py PROFILE OUT.yaml PARAM=FACTOR [PARAM=FACTOR ...] [--name NAME]

Reads the profile, resolves its plant preset into the plant section, multiplies each named
plant parameter by its factor and writes the copy (its name NAME, default the file's stem)
with the profile's own control section, scales, limits and reference. The copy is what
`grc-hil advise` is run on to see whether the advice tracks on a new size (README "Scaling
advisor", "On a new actuator size"); `python tools/advise_audit.py OUT.yaml` then compares
the profile's own scales with the advised ones on it. Only the plant section changes, the
one section the controller and the advisor never read.
"""

from __future__ import annotations

import argparse
import os
import sys

import yaml

from grc_hil.config.profile import load_profile
from grc_hil.emulation.plants import load_preset
from grc_hil.errors import GrcHilError


def scaled_copy(profile: str, out: str, factors: dict[str, float], name: str | None = None) -> str:
    """Write the copy; returns its path. An unknown parameter is a GrcHilError naming it."""
    prof = load_profile(profile)
    src = prof.source
    raw = yaml.safe_load(prof.text)
    plant = dict(raw["plant"])
    params = dict(load_preset(plant["preset"])["params"]) if "preset" in plant else {}
    params.update(plant.get("params") or {})
    for key, factor in factors.items():
        if key not in params:
            raise GrcHilError(f"{src}: plant parameter {key!r} not set; parameters: {', '.join(params)}")
        params[key] = float(params[key]) * factor
    plant["params"] = params
    raw["plant"] = plant
    raw["name"] = name or os.path.splitext(os.path.basename(out))[0]
    with open(out, "w", encoding="utf-8") as f:
        yaml.safe_dump(raw, f, sort_keys=False, allow_unicode=True)
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("profile", help="profile name or file")
    ap.add_argument("out", help="the copy's file")
    ap.add_argument("factors", nargs="+", help="PARAM=FACTOR, e.g. bore=2 m=2")
    ap.add_argument("--name", help="the copy's profile name (default: the file's stem)")
    args = ap.parse_args(argv)
    factors = {}
    for item in args.factors:
        key, _, val = item.partition("=")
        try:
            factors[key] = float(val)
        except ValueError:
            print(f"{item}: expected PARAM=FACTOR with a number", file=sys.stderr)
            return 2
    try:
        print(scaled_copy(args.profile, args.out, factors, args.name))
    except GrcHilError as exc:
        print(exc, file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
