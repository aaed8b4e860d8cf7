"""The package is layered: each top-level unit imports only the units below it.

The order is the README's layout section: errors, files, data and units (leaves) < control < inputs <
bus < config < runtime < telemetry < emulation < analysis < commands < cli. A module-level
or function-level import that reaches up (or across into a later layer) fails here, so no
import cycle between units can form.
"""

from __future__ import annotations

import ast
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "grc_hil"
ORDER = [
    "errors",
    "files",
    "data",
    "units",
    "control",
    "inputs",
    "bus",
    "config",
    "runtime",
    "telemetry",
    "emulation",
    "analysis",
    "commands",
    "cli",
]
# importable from everywhere: the version, errors, the file reader, data folders, unit tables
LEAVES = {
    "errors",
    "files",
    "data",
    "units",
    "__init__",
    "__version__",
}


def unit_of(module: str) -> str:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else "__init__"


def imports(path: Path) -> list[tuple[str, int]]:
    out = []
    for n in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
        if isinstance(n, ast.ImportFrom) and n.module and n.module.split(".")[0] == "grc_hil":
            if n.module == "grc_hil":
                out += [(f"grc_hil.{a.name}", n.lineno) for a in n.names]
            else:
                out.append((n.module, n.lineno))
        elif isinstance(n, ast.Import):
            out += [(a.name, n.lineno) for a in n.names if a.name.split(".")[0] == "grc_hil"]
        elif isinstance(n, ast.ImportFrom) and n.level:
            raise AssertionError(f"{path}:{n.lineno}: relative import; use grc_hil.… paths")
    return out


def test_every_unit_is_in_the_order():
    units = {p.stem if p.is_file() else p.name for p in PKG.iterdir() if not p.name.startswith("__")}
    units = {u for u in units if (PKG / u).is_dir() or (PKG / f"{u}.py").is_file()}
    assert units <= set(ORDER), f"units missing from the layer order: {sorted(units - set(ORDER))}"


def test_imports_run_downward_only():
    bad = []
    for path in sorted(PKG.rglob("*.py")):
        rel = path.relative_to(PKG.parent).with_suffix("")
        me = unit_of(".".join(rel.parts))
        if me in ("__init__",):
            continue
        for mod, line in imports(path):
            other = unit_of(mod)
            if other == me or other in LEAVES:
                continue
            if ORDER.index(other) > ORDER.index(me):
                bad.append(f"{path.relative_to(PKG.parent)}:{line}: {me} imports {mod} (above it)")
    assert not bad, "\n".join(bad)
