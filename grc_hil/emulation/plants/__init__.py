"""Plant emulators: the physics of each actuator (paper eqs. 1–17) for the far side of the bus.

    from grc_hil.emulation.plants import build_plant
    plant = build_plant(profile.plant, profile.source, seed=1)
    plant.step({"valve": 2.0}, 1e-3); plant.measure()

A plant section:

    plant:
      model: hydraulic_cylinder   # a MODELS key
      preset: hda_cylinder        # optional: start from grc_hil/plants/presets/<name>.yaml
      step_s: 1.0e-4              # optional internal integration step
      params: {...}               # model parameters (describe(model) lists them)
      load: [{kind: constant, value: 1000.0}, {kind: sine, amplitude: 200, freq_hz: 1}]
      supply: {kind: sine, amplitude_frac: 0.05, freq_hz: 2.0, noise_frac: 0.01}
      sensors: {position: {noise_std: 1.0e-6, quantum: 1.0e-6}}
      initial: {position: 0.0}

With `preset:`, the preset's section is the base and the given keys override it
(`params` and `sensors` are merged key by key, the others replace).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

from grc_hil.emulation.plants.base import Plant, rng_from_seed
from grc_hil.emulation.plants.hydraulic_cylinder import HydraulicCylinder
from grc_hil.emulation.plants.hydraulic_motor import HydraulicMotor
from grc_hil.emulation.plants.physical import PhysicalPlant
from grc_hil.emulation.plants.pmsm import PMSM
from grc_hil.emulation.plants.pneumatic_cylinder import PneumaticCylinder, PneumaticCylinderValve
from grc_hil.emulation.plants.pneumatic_linear import PneumaticLinear
from grc_hil.emulation.plants.universal_motor import UniversalMotor
from grc_hil.errors import ConfigError

MODELS: dict[str, type[PhysicalPlant]] = {
    cls.model: cls
    for cls in (
        UniversalMotor,
        PMSM,
        HydraulicCylinder,
        HydraulicMotor,
        PneumaticCylinder,
        PneumaticCylinderValve,
        PneumaticLinear,
    )
}

PRESET_DIR = Path(__file__).with_name("presets")
_SECTION_KEYS = {"model", "preset", "step_s", "params", "load", "supply", "sensors", "initial", "perturb"}

__all__ = [
    "MODELS",
    "PhysicalPlant",
    "Plant",
    "build_plant",
    "describe",
    "load_preset",
    "presets",
    "rng_from_seed",
]


def presets() -> list[str]:
    """Names of the bundled parameter sets (grc_hil/plants/presets/*.yaml)."""
    return sorted(p.stem for p in PRESET_DIR.glob("*.yaml"))


def load_preset(name: str, source: str = "<preset>", path: str = "plant.preset") -> dict:
    """The plant section of a bundled preset (a fresh copy)."""
    from grc_hil.files import read_yaml

    f = PRESET_DIR / f"{name}.yaml"
    if not isinstance(name, str) or "/" in name or not f.is_file():
        raise ConfigError(source, path, f"unknown preset {name!r}; presets: {', '.join(presets())}")
    _, data = read_yaml(f, "plant preset", empty_ok=True)
    if not isinstance(data, dict) or not isinstance(data.get("plant"), dict):
        raise ConfigError(str(f), "plant", "a preset file holds one mapping under the top key plant:")
    return copy.deepcopy(data["plant"])


def _merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        if k == "preset":
            continue
        if k in ("params", "sensors", "initial") and isinstance(v, dict) and isinstance(out.get(k), dict):
            merged = dict(out[k])
            merged.update(v)
            out[k] = merged
        else:
            out[k] = v
    return out


def resolve(section: Any, source: str) -> dict:
    """Validate the top level of a plant section and apply `preset:`."""
    if not isinstance(section, dict):
        raise ConfigError(source, "plant", "expected a mapping with at least model: or preset:")
    section = dict(section)
    for k in section:
        if k not in _SECTION_KEYS:
            raise ConfigError(source, f"plant.{k}", f"unknown key; known: {', '.join(sorted(_SECTION_KEYS))}")
    if "preset" in section:
        base = load_preset(section["preset"], source)
        if "model" in section and section["model"] != base.get("model"):
            raise ConfigError(
                source,
                "plant.model",
                f"preset {section['preset']!r} is a {base.get('model')!r} plant, not {section['model']!r}",
            )
        section = _merge(base, section)
    return section


def build_plant(
    section: dict, source: str = "<plant>", seed: int | None = None, scale: dict[str, float] | None = None
) -> PhysicalPlant:
    """Build the plant a profile's `plant:` section describes.

    `scale` multiplies named parameters (and `load`, the whole load) after validation
    of their names: the ±20 % robustness runs. `seed` makes sensor noise and supply
    noise reproducible (None: fresh entropy)."""
    section = resolve(section, source)
    model = section.get("model")
    if model not in MODELS:
        raise ConfigError(
            source, "plant.model", f"unknown plant model {model!r}; models: {', '.join(sorted(MODELS))}"
        )
    if "perturb" in section:
        raise ConfigError(
            source,
            "plant.perturb",
            "not supported in the plant section; robustness runs scale parameters from the command line",
        )
    cls = MODELS[model]
    return cls(
        section.get("params"),
        step_s=section.get("step_s"),
        load=section.get("load"),
        supply=section.get("supply"),
        sensors=section.get("sensors"),
        initial=section.get("initial"),
        seed=seed,
        source=source,
        scale=scale,
    )


def describe(model: str) -> dict:
    """Parameters (name, unit, meaning, default), inputs and outputs of a model."""
    if model not in MODELS:
        raise ConfigError(
            "<plant>", "plant.model", f"unknown plant model {model!r}; models: {', '.join(sorted(MODELS))}"
        )
    return MODELS[model].describe()


def describe_text(model: str) -> str:
    """`describe` as a few readable lines (for `grc-hil check --explain`)."""
    d = describe(model)
    lines = [
        f"{d['model']}: {d['summary']}",
        f"  inputs: {', '.join(d['inputs'])}",
        f"  outputs: {', '.join(d['outputs'])}",
        f"  load: {d['load_unit']}",
        "  params:",
    ]
    for p in d["params"]:
        dflt = "required" if p["required"] else f"default {p['default']}"
        lines.append(f"    {p['name']:<16} [{p['unit']}] {p['meaning']} ({dflt})")
    lines.append("  initial: " + ", ".join(f"{p['name']} [{p['unit']}]" for p in d["initial"]))
    return "\n".join(lines)
