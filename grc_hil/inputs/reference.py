"""`JoystickReference`: a joystick source driving the shaping pipeline each cycle.

Same interface as the trajectory references (`sample(t) -> (x_d, ẋ_d, ẍ_d)`), but it
is live: each `sample(t)` first polls the source (non-blocking), then advances the
shaper to t. Call it once per control cycle with the loop's clock (or simulated time).
"""

from __future__ import annotations

from .base import JoystickSource
from .config import JoystickConfig, make_source, parse_joystick_config
from .shaping import Shaper, ShaperParams


class JoystickReference:
    kind = "joystick"

    def __init__(self, source: JoystickSource, params: ShaperParams, x0: float = 0.0):
        self.source = source
        self.params = params
        self.shaper = Shaper(params, x0)

    def start(self, t: float, x0: float = 0.0) -> None:
        """Begin at time t from position x0 (the measured position: no initial step)."""
        self.shaper.reset(x0, t)

    def sample(self, t: float) -> tuple[float, float, float]:
        try:
            state = self.source.poll(t)
        except Exception:  # a failing device is a missing input: deadman, never a crash
            self.source.health.errors += 1
            state = None
        return self.shaper.step(state, t)

    @property
    def deadman(self) -> str | None:
        return self.shaper.reason

    def diagnostics(self) -> dict:
        d = self.shaper.diagnostics()
        d["source"] = self.source.name
        d["input"] = self.source.health.as_dict()
        return d

    def close(self) -> None:
        self.source.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def build_joystick_reference(cfg: dict | JoystickConfig, source: str = "config",
                             keypath: str = "reference", *, v_max: float | None = None,
                             a_max: float | None = None, source_override: dict | None = None,
                             feed_factory=None, base_dir=None, x0: float = 0.0) -> JoystickReference:
    """Validate `cfg` (a `reference: {kind: joystick}` mapping) and open its source.

    `v_max`/`a_max`: defaults from the profile's limits; `source_override`: e.g.
    {"kind": "file", "path": FILE} for `sim --joystick FILE`; `feed_factory(keys)`: builds
    the Zenoh feed (grc_hil.telemetry) for `source: {kind: zenoh}`; `base_dir`: relative
    file paths resolve against it (the profile's folder)."""
    jc = cfg if isinstance(cfg, JoystickConfig) else parse_joystick_config(
        cfg, source, keypath, v_max=v_max, a_max=a_max, source_override=source_override)
    src = make_source(jc.source, feed_factory=feed_factory, base_dir=base_dir, origin=source,
                      keypath=f"{keypath}.source")
    return JoystickReference(src, jc.params, x0)
