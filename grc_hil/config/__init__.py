"""Configuration: actuator profiles (Table 1 of the paper as data, `profile.py`) and the
daemon's config (`daemon.py`), read and validated with one-line errors.

Imports control, inputs and bus only; nothing here runs a loop or opens a bus."""
