"""`literal: true`: GRC in the paper's literal form (u0 unsaturated; PDA x3d = ẍ_d)."""

import dataclasses

import pytest

from grc_hil.cli import main
from grc_hil.config.profile import PROFILE_DIR, load_profile
from grc_hil.control import make_controller


def test_literal_leaves_u0_unsaturated_and_the_default_clips_it():
    spec = load_profile("hda_cylinder").control
    lim = spec.controls[0].u_max
    x = [-100.0 * lim, 0.0, 0.0]  # far below the reference: u0 asks for more than its limit
    ref = (0.0, 0.0, 0.0)
    default = make_controller("grc", spec)
    default.update(x, ref)
    assert default.u_sat[0] == lim and default.u[0] > lim
    lit = make_controller("grc", spec, {"literal": True})
    lit.update(x, ref)
    assert lit.u_sat[0] == lit.u[0] > lim
    # the real command stays inside its limits either way
    for c in (default, lit):
        lo, hi = spec.controls[2].u_min, spec.controls[2].u_max
        assert lo <= c.u_sat[2] <= hi


def test_literal_pda_tracks_the_reference_acceleration():
    spec = load_profile("pda_cylinder").control
    s1, s3 = spec.states[0].scale, spec.states[2].scale
    c = make_controller("grc", dataclasses.replace(spec, literal=True))
    acc = 0.4  # ẍ_d in x1 units/s²
    c.update([0.0, 0.0, 0.0], (0.0, 0.0, acc))
    assert c.z[2] == pytest.approx(-acc * s3 / s1)  # z3 = x3 − ẍ_d (in x3 units)
    d = make_controller("grc", spec)
    d.update([0.0, 0.0, 0.0], (0.0, 0.0, acc))
    assert d.z[2] == pytest.approx(-d.u_sat[1])  # the chained reading: z3 = x3 − Sat(u1)


def test_literal_is_a_profile_option_and_a_bad_value_is_one_line(tmp_path, capsys):
    text = open(f"{PROFILE_DIR}/pda_cylinder.yaml", encoding="utf-8").read()
    good = tmp_path / "lit.yaml"
    good.write_text(text.replace("kind: pda\n", "kind: pda\nliteral: true\n"), encoding="utf-8")
    assert load_profile(str(good)).control.literal is True
    assert make_controller("grc", load_profile(str(good)).control).literal is True
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("kind: pda\n", "kind: pda\nliteral: yes please\n"), encoding="utf-8")
    assert main(["check", str(bad)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "literal" in err[0]


def test_grc_refuses_a_tuning_it_does_not_have():
    with pytest.raises(ValueError, match="no tuning"):
        make_controller("grc", load_profile("pda_cylinder").control, {"k": 3})
