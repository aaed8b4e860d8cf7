"""Operator inputs: joystick sources (js device, evdev, J1939 BJM1, recorded sessions,
value feeds such as the Zenoh reference topic) and the shaping that turns one axis into
a velocity reference (x_d, ẋ_d, ẍ_d) with dead band, expo, rate limit and deadman."""

from .base import ERROR, NOT_AVAILABLE, OK, InputHealth, JoystickSource, JoystickState
from .config import JoystickConfig, make_source, parse_joystick_config
from .feed import FeedSample, FeedSource, ReferenceFeed
from .reference import JoystickReference, build_joystick_reference, session_reference
from .session import FileJoystickSource, Session, load_session
from .shaping import Shaper, ShaperParams, dead_band, expo, rate_limit, shape_axis

__all__ = [
    "ERROR", "NOT_AVAILABLE", "OK", "InputHealth", "JoystickSource", "JoystickState",
    "JoystickConfig", "make_source", "parse_joystick_config",
    "FeedSample", "FeedSource", "ReferenceFeed",
    "JoystickReference", "build_joystick_reference", "session_reference",
    "FileJoystickSource", "Session", "load_session",
    "Shaper", "ShaperParams", "dead_band", "expo", "rate_limit", "shape_axis",
]
