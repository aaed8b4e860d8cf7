"""Operator inputs: joystick sources (js device, evdev, J1939 BJM1, recorded sessions,
value feeds such as the Zenoh reference topic) and the shaping that turns one axis into
a velocity reference (x_d, ẋ_d, ẍ_d) with dead band, expo, rate limit and deadman."""

from grc_hil.inputs.base import ERROR, NOT_AVAILABLE, OK, InputHealth, JoystickSource, JoystickState
from grc_hil.inputs.config import JoystickConfig, make_source, parse_joystick_config
from grc_hil.inputs.feed import FeedSample, FeedSource, ReferenceFeed
from grc_hil.inputs.reference import JoystickReference, build_joystick_reference, session_reference
from grc_hil.inputs.session import FileJoystickSource, Session, load_session
from grc_hil.inputs.shaping import Shaper, ShaperParams, dead_band, expo, rate_limit, shape_axis

__all__ = [
    "ERROR",
    "NOT_AVAILABLE",
    "OK",
    "FeedSample",
    "FeedSource",
    "FileJoystickSource",
    "InputHealth",
    "JoystickConfig",
    "JoystickReference",
    "JoystickSource",
    "JoystickState",
    "ReferenceFeed",
    "Session",
    "Shaper",
    "ShaperParams",
    "build_joystick_reference",
    "dead_band",
    "expo",
    "load_session",
    "make_source",
    "parse_joystick_config",
    "rate_limit",
    "session_reference",
    "shape_axis",
]
