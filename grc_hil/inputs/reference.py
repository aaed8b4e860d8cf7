"""`JoystickReference`: a joystick source driving the shaping pipeline each cycle.

Same interface as the trajectory references (`sample(t) -> (x_d, ẋ_d, ẍ_d)`), but it
is live: each `sample(t)` first polls the source (non-blocking), then advances the
shaper to t. Call it once per control cycle with the loop's clock (or simulated time).
"""

from __future__ import annotations

from grc_hil.inputs.base import JoystickSource
from grc_hil.inputs.config import JoystickConfig, make_source, parse_joystick_config
from grc_hil.inputs.shaping import Shaper, ShaperParams


class JoystickReference:
    kind = "joystick"

    def __init__(self, source: JoystickSource, params: ShaperParams, x0: float = 0.0):
        self.source = source
        self.params = params
        self.shaper = Shaper(params, x0)

    @property
    def duration(self) -> float:
        """Length of a replayed session (0 for live sources, which have no end)."""
        session = getattr(self.source, "session", None)
        return session.duration if session is not None else 0.0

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


def build_joystick_reference(
    cfg: dict | JoystickConfig,
    source: str = "config",
    keypath: str = "reference",
    *,
    v_max: float | None = None,
    a_max: float | None = None,
    source_override: dict | None = None,
    feed_factory=None,
    base_dir=None,
    x0: float = 0.0,
) -> JoystickReference:
    """Validate `cfg` (a `reference: {kind: joystick}` mapping) and open its source.

    `v_max`/`a_max`: defaults from the profile's limits; `source_override`: e.g.
    {"kind": "file", "path": FILE} for `sim --joystick FILE`; `feed_factory(keys)`: builds
    the Zenoh feed (grc_hil.telemetry.zenoh) for `source: {kind: zenoh}`; `base_dir`: relative
    file paths resolve against it (the profile's folder)."""
    jc = (
        cfg
        if isinstance(cfg, JoystickConfig)
        else parse_joystick_config(
            cfg, source, keypath, v_max=v_max, a_max=a_max, source_override=source_override
        )
    )
    src = make_source(
        jc.source, feed_factory=feed_factory, base_dir=base_dir, origin=source, keypath=f"{keypath}.source"
    )
    return JoystickReference(src, jc.params, x0)


_PROFILE_COMMON = {"error_state", "limits", "remote"}


def session_reference(path, profile, *, x0: float = 0.0, **overrides) -> JoystickReference:
    """`grc-hil sim PROFILE --joystick FILE`: the profile's joystick shaping fed by a file.

    The shaping comes from the profile's `reference:` section: either the section itself
    (`kind: joystick`) or its `joystick:` sub-mapping (a trajectory profile that can also
    be driven by a joystick). Its `source` is replaced by the file; axis, invert, enable
    button, dead band and expo the profile leaves open come from the session header's
    `mapping` when it has one. v_max / a_max default
    to `reference.limits` (`v_max`/`velocity`, `a_max`/`acceleration`: a number or
    [lo, hi]) when the joystick mapping does not give them."""
    import os

    from grc_hil.errors import ConfigError

    section = dict(getattr(profile, "reference_section", None) or {})
    src_name = getattr(profile, "source", "profile")
    if section.get("kind") == "joystick":
        jcfg = {k: v for k, v in section.items() if k not in _PROFILE_COMMON}
        keypath = "reference"
    else:
        given = section.get("joystick")
        keypath = "reference.joystick"
        if given is None:
            given = {}
        if not isinstance(given, dict):
            raise ConfigError(src_name, keypath, "expected a mapping of joystick shaping settings")
        jcfg = dict(given)
    if keypath == "reference.joystick":
        # the recording's own wiring (header "mapping") where the profile says nothing
        from grc_hil.inputs.session import load_session

        mapping = load_session(path).header.get("mapping") or {}
        for k, v in mapping.items():
            jcfg.setdefault(k, v)
    jcfg.update(overrides)
    jcfg.pop("source", None)
    limits = section.get("limits") or {}
    v_max = a_max = None
    if isinstance(limits, dict):
        v_max = _limit(limits, ("v_max", "velocity"))
        a_max = _limit(limits, ("a_max", "acceleration"))
    # the --joystick path is relative to the working directory, like any argument
    return build_joystick_reference(
        jcfg,
        src_name,
        keypath,
        v_max=v_max,
        a_max=a_max,
        source_override={"kind": "file", "path": os.fspath(path)},
        x0=x0,
    )


def _limit(limits: dict, names) -> float | None:
    for n in names:
        v = limits.get(n)
        if isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(q, (int, float)) for q in v):
            return float(min(abs(v[0]), abs(v[1])))
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return float(abs(v))
    return None
