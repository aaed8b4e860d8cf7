"""`grc-hil sim` gives bit-identical arrays to the reference revision's for a fixed seed.

The reference is the revision that rearranged the PMSM sub-step and the Park transform for
fewer operations (a9a02fb; every figure moved in its fifth digit at most). Before it the
reference was the revision before the lockstep fast paths (loop, supervisor, emulator,
buses), 0fb42ab, against which they were all shown to leave what the controller sees and
commands unchanged. Both trees simulate the same profile files (the reference's own
copies), each in its own process, on both seams (in process and python-can's virtual CAN
bus); one run also faults mid-way (a non-finite sensor), so the fault path is compared too.
When a later change alters the simulation on purpose (a plant model, a controller), move
REFERENCE to it.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: the PMSM sub-step and Park transform with fewer operations
REFERENCE = "a9a02fb"
PROFILES = ("pmsm_linear_eda_cst", "hda_wheel_motor", "pmsm_linear_eda")
BUSES = ("inproc", "virtual")
ARRAYS = ("t", "x", "ref", "desired", "u", "u_raw", "chi_hat", "running")

_SCRIPT = """
import json, sys
import numpy as np
import grc_hil.emulation.plants as plants
from grc_hil.analysis import sim
from grc_hil.config.profile import load_profile

out, runs, ARRAYS = sys.argv[1], json.loads(sys.argv[2]), sys.argv[3].split(",")
build = plants.build_plant

def nan_after(after_s):
    def wrapped(*a, **kw):
        p = build(*a, **kw)
        measure, n = p.measure, [0]
        def measured():
            m = measure()
            n[0] += 1
            if n[0] > after_s * rate:
                m[signal] = float("nan")
            return m
        p.measure = measured
        return p
    return wrapped

res = {}
for name, path, bus, fault in runs:
    p = load_profile(path)
    rate, signal = p.control.rate_hz, p.control.signals_used[0]
    plants.build_plant = nan_after(0.4) if fault else build
    r = sim.run(p, duration=0.8, seed=7, bus=bus)
    for a in ARRAYS:
        res[f"{name}/{a}"] = np.ascontiguousarray(getattr(r, a))
    res[f"{name}/end"] = np.array(json.dumps([r.final_state, [dict(f) for f in r.faults], r.cycles]))
np.savez(out, **res)
"""


def _export(rev: str, into) -> str:
    try:
        arch = subprocess.run(["git", "-C", ROOT, "archive", rev], check=True, capture_output=True).stdout
    except (OSError, subprocess.CalledProcessError) as exc:
        pytest.fail(f"the reference revision {rev} cannot be exported from {ROOT}: {exc}")
    subprocess.run(["tar", "-x", "-C", str(into)], input=arch, check=True)
    return str(into)


def _simulate(tree: str, runs: list, out) -> dict:
    env = {**os.environ, "PYTHONPATH": tree}
    r = subprocess.run(
        [sys.executable, "-c", _SCRIPT, str(out), json.dumps(runs), ",".join(ARRAYS)],
        env=env,
        cwd=tree,
        capture_output=True,
        text=True,
    )
    assert r.returncode == 0, f"{tree}: {r.stderr[-2000:]}"
    with np.load(out) as z:
        return {k: z[k] for k in z.files}


@pytest.mark.slow
def test_sim_arrays_are_bit_identical_to_the_reference(tmp_path):
    ref_tree = tmp_path / "ref"
    ref_tree.mkdir()
    _export(REFERENCE, ref_tree)
    runs = [
        (f"{p}@{bus}", str(ref_tree / "profiles" / f"{p}.yaml"), bus, False)
        for p in PROFILES
        for bus in BUSES
    ]
    runs += [(f"{PROFILES[0]}@{bus}+fault", runs[0][1], bus, True) for bus in BUSES]
    before = _simulate(str(ref_tree), runs, tmp_path / "before.npz")
    after = _simulate(ROOT, runs, tmp_path / "after.npz")
    assert sorted(before) == sorted(after)
    for name, *_ in runs:
        end_b, end_a = json.loads(str(before[f"{name}/end"])), json.loads(str(after[f"{name}/end"]))
        assert end_a == end_b, name
        for a in ARRAYS:
            b, x = before[f"{name}/{a}"], after[f"{name}/{a}"]
            assert b.dtype == x.dtype and b.shape == x.shape, (name, a)
            assert b.tobytes() == x.tobytes(), f"{name}: {a} differs from {REFERENCE}'s"
    # the fault runs did fault, so the fault path was compared too
    for bus in BUSES:
        assert json.loads(str(after[f"{PROFILES[0]}@{bus}+fault/end"]))[0] == "FAULT"
