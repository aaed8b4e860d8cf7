"""Several emulators on one bus segment, paced together (``grc-hil emulate --slaves N``).

One plant and one device (an EtherCAT slave of the segment) per member; each cycle steps
every member in segment order on the same absolute deadline, as the drives of one machine
run side by side.
"""

from __future__ import annotations

from grc_hil.emulation.emulator import Emulator


class EmulatorGroup(Emulator):
    def __init__(self, members: list[Emulator]):
        if not members:
            raise ValueError("an emulator group needs at least one member")
        first = members[0]
        super().__init__(first.plant, first.device, first.safe, first.period, first.watchdog_s)
        self.members = members
        self.stats = first.stats

    def publish(self, now: float) -> None:
        for m in self.members:
            m.publish(now)

    def cycle(self, now: float, periods: int = 1) -> None:
        for m in self.members:
            m.cycle(now, periods)
