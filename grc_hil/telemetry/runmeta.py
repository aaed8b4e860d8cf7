"""Run metadata that `sim` and `run` write into the MCAP log (the `grc_hil` metadata record)
and `grc-hil report` shows: what ran, from which profile text, with what, on which bus."""

from __future__ import annotations

import hashlib
import json


def profile_sha256(profile) -> str:
    """SHA-256 of the profile's text as it was loaded (the attachment in the log)."""
    return hashlib.sha256(profile.text.encode("utf-8")).hexdigest()


def run_metadata(command: str, axes, seed: int | None = None, **extra) -> dict[str, str]:
    """`axes`: (name, profile, controller, bus) per axis. Keys per axis are `<axis>.profile`,
    `.profile_sha256`, `.controller`, `.bus`, `.error_state` (the state whose error the
    metrics report), `.command_units` (JSON {command: unit}) and `.states_si` (JSON list,
    per state its scale, offset, signal and the signal's SI unit: grc_hil.units.StateSI, so
    that `report` shows SI); with one axis the same without the prefix too. All values are
    strings (MCAP metadata)."""
    from grc_hil.units import states_si_json

    out: dict[str, str] = {"command": command}
    out["seed"] = str(seed) if seed is not None else "none (a live run)"
    names = []
    for name, profile, controller, bus in axes:
        spec = profile.control
        units = {spec.command_of(v): spec.controls[v].unit for v in spec.real_inputs}
        fields = {
            "profile": profile.name,
            "profile_sha256": profile_sha256(profile),
            "controller": controller,
            "bus": str(bus),
            "error_state": spec.states[spec.error_state].name,
            "command_units": json.dumps(units, ensure_ascii=False),
            "states_si": states_si_json(profile),
        }
        names.append(name)
        out.update({f"{name}.{k}": v for k, v in fields.items()})
        if len(axes) == 1:
            out.update(fields)
    out["axes"] = ",".join(names)
    out.update({k: str(v) for k, v in extra.items()})
    return out
