"""grc-hil: hardware-in-the-loop bridge for servo-driven actuators with model-free GRC."""

__version__ = "0.1.0"
