"""Payload encoding: valid JSON whatever the loop hands over (NaN, numpy), same with or without orjson."""

from __future__ import annotations

import json

import numpy as np

from grc_hil.telemetry.zenoh import SCHEMAS, STATE, _dumps_std, dumps, key_of, to_foxglove_log, to_payload


def test_nonfinite_and_numpy_become_valid_json():
    rec = {
        "kind": "state",
        "axis": "a",
        "t": 1.0,
        "cycle": 3,
        "x": np.array([1.0, np.nan]),
        "x_d": [float("inf"), 0.0],
        "e": [np.float64(0.5), -0.0],
        "saturated": [np.bool_(True), False],
        "chi_hat": (0.1, 0.2),
    }
    for enc in (dumps, _dumps_std):
        msg = json.loads(
            enc(to_payload(rec, "n")), parse_constant=lambda c: (_ for _ in ()).throw(ValueError(c))
        )
        assert msg["schema"] == STATE and msg["node"] == "n" and "kind" not in msg
        assert msg["x"] == [1.0, None] and msg["x_d"] == [None, 0.0] and msg["e"] == [0.5, -0.0]
        assert msg["saturated"] == [True, False] and msg["chi_hat"] == [0.1, 0.2]
        assert set(SCHEMAS[STATE]["required"]) <= set(msg)


def test_keys_and_log_conversion():
    assert key_of({"kind": "state", "axis": "a"}, "n") == "grc/n/a/state"
    assert key_of({"kind": "command", "axis": "a"}, "n") == "grc/n/a/command"
    assert key_of({"kind": "loop"}, "n") == "grc/n/loop" and key_of({"kind": "event"}, "n") == "grc/n/events"
    assert key_of({"kind": "?"}, "n") is None
    log = to_foxglove_log({"level": "fatal", "message": "m", "code": "c", "axis": None}, "n", 12.9999999999)
    assert log["level"] == 5 and log["name"] == "n" and log["file"] == "c" and log["line"] == 0
    assert log["timestamp"]["sec"] == 12 and 0 <= log["timestamp"]["nsec"] <= 999_999_999
