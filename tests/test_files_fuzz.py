"""Every file reader under Hypothesis: any bytes, any number in any field, end in a value or in
one GrcHilError, never another exception, never a non-finite or unbounded number accepted.

Cases per run (the README quotes the total): see `CASES`.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from grc_hil.config.profile import MAX_RATE_HZ, load_profile
from grc_hil.errors import GrcHilError
from grc_hil.files import load_yaml
from grc_hil.inputs.session import load_session
from grc_hil.runtime.loop import LoopConfig

ROOT = Path(__file__).resolve().parents[1]
TEXT = (ROOT / "profiles" / "pmsm_linear_eda.yaml").read_text(encoding="utf-8")
NUMBER = re.compile(r"(?<=: )-?[0-9][0-9._e+-]*(?=\s|$)", re.M)
SPOTS = [m.span() for m in NUMBER.finditer(TEXT)]
CASES = {"bytes_profile": 400, "numbers_profile": 600, "yaml_text": 600, "session": 500, "loop": 400}
FUZZ = settings(
    deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow]
)

numbers = st.one_of(
    st.integers(min_value=-(10**30), max_value=10**30),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(["1" + "0" * 400, "9" * 5000, "1e400", "-1e400", ".inf", ".nan", "0x7fffffffffffffffff"]),
)


def _write(tmp_path, name, data: bytes) -> Path:
    p = tmp_path / name
    p.write_bytes(data)
    return p


@settings(FUZZ, max_examples=CASES["bytes_profile"])
@given(data=st.binary(max_size=2048))
def test_any_bytes_as_a_profile(tmp_path, data):
    try:
        load_profile(str(_write(tmp_path, "p.yaml", data)))
    except GrcHilError:
        pass


@settings(FUZZ, max_examples=CASES["numbers_profile"])
@given(
    which=st.lists(st.integers(0, len(SPOTS) - 1), min_size=1, max_size=4),
    values=st.lists(numbers, min_size=4),
)
@pytest.mark.slow
def test_any_number_in_any_field_of_a_profile(tmp_path, which, values):
    text = TEXT
    # from the end, so that the earlier spans stay valid
    for i, v in sorted(dict(zip(which, values)).items(), reverse=True):
        a, b = SPOTS[i]
        text = text[:a] + str(v) + text[b:]
    try:
        prof = load_profile(str(_write(tmp_path, "p.yaml", text.encode("utf-8"))))
    except GrcHilError:
        return
    spec = prof.control
    assert 0 < spec.rate_hz <= MAX_RATE_HZ
    for s in spec.states:
        assert math.isfinite(s.scale) and s.scale != 0 and math.isfinite(s.offset)
    for c in spec.controls:
        vals = (c.u_min, c.u_max, c.k, c.eps, c.gamma, c.delta, c.chi_hat0, c.neutral)
        assert all(math.isfinite(x) for x in vals)
    assert math.isfinite(prof.reference.duration)
    assert all(math.isfinite(x) for x in prof.reference.sample(prof.reference.duration / 2))


yaml_atoms = st.sampled_from(
    [
        "[",
        "]",
        "{",
        "}",
        ": ",
        "- ",
        "\n",
        "  ",
        "&a ",
        "*a",
        "1e999",
        "9" * 50,
        "!!binary",
        "'",
        '"',
        "#",
        ",",
        "? ",
        "|",
        ">",
    ]
)


@pytest.mark.slow
@settings(FUZZ, max_examples=CASES["yaml_text"])
@given(parts=st.lists(st.one_of(yaml_atoms, st.text(max_size=8)), max_size=200))
def test_any_yaml_text_loads_or_fails_in_one_error(parts):
    try:
        load_yaml("".join(parts), "<fuzz>")
    except GrcHilError:
        pass


session_lines = st.one_of(
    st.just('{"schema": "grc_hil.joystick_session/1", "axes": 2, "buttons": 1}'),
    st.builds(
        lambda t, a, b, bt: f'{{"t": {t}, "axes": [{a}, {b}], "buttons": [{bt}]}}',
        numbers,
        numbers,
        numbers,
        st.sampled_from(["0", "1", "true", "2", "0.5", "[]"]),
    ),
    st.text(max_size=40),
    st.just("[" * 3000 + "]" * 3000),
)


@pytest.mark.slow
@settings(FUZZ, max_examples=CASES["session"])
@given(lines=st.lists(session_lines, max_size=12), raw=st.binary(max_size=64))
def test_any_session_loads_or_fails_in_one_error(tmp_path, lines, raw):
    for data in ("\n".join(lines).encode("utf-8"), raw):
        try:
            sess = load_session(_write(tmp_path, "s.jsonl", data))
        except GrcHilError:
            continue
        for e in sess.events:
            assert math.isfinite(e.t) and all(-1.0 <= a <= 1.0 for a in e.axes)


@settings(FUZZ, max_examples=CASES["loop"])
@given(
    key=st.sampled_from(
        ["rate_hz", "spin_s", "catch_up_max", "stats_window", "status_interval_s", "reset_wait_s"]
    ),
    value=st.one_of(numbers, st.text(max_size=4), st.none(), st.booleans()),
)
def test_any_loop_setting(key, value):
    try:
        cfg = LoopConfig(**{key: value})
    except GrcHilError:
        return
    assert 0 < cfg.rate_hz <= MAX_RATE_HZ and 1 <= cfg.stats_window <= 1_000_000


@pytest.mark.parametrize("name", sorted(p.name for p in (ROOT / "profiles").glob("*.yaml")))
def test_every_shipped_profile_still_loads(name):
    load_profile(str(ROOT / "profiles" / name))
