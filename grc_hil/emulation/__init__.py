"""The far side of the bus: plant physics after the paper's eqs. 1–17 (`plants/`) and the
emulator that serves a plant on a device-side bus with the device's own watchdog.

The only code that reads a profile's `plant:` section. Controllers never see it."""
