"""What engineers run on top of the loop: `sim` (the runtime loop against the emulator under
a fake clock), `reproduce`, `tune`, `bench`, `report`, plots and `top`."""
