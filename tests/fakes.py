"""Fakes of the loop's ports (bus, controller, axis) and a cycle-by-cycle loop driver on a
fake clock, shared by the loop, safety, realtime and drive-fault tests."""

from __future__ import annotations

import contextlib

from grc_hil.bus.base import Bus, Health, Sample
from grc_hil.runtime.axis import AxisPorts
from grc_hil.runtime.clock import FakeClock
from grc_hil.runtime.handoff import ListSink
from grc_hil.runtime.loop import Loop, LoopConfig
from grc_hil.runtime.safety import SafetyConfig


# fakes
class FakeBus(Bus):
    """Controller-side bus: every read returns each value in `values` stamped `now` (fresh),
    except signals in `stale` (stamped `stale_at`) and `missing` (absent)."""

    def __init__(self, values=None):
        self.values = dict(values or {"position": 0.0, "velocity": 0.0})
        self.stale: set[str] = set()
        self.stale_at = -1e9
        self.missing: set[str] = set()
        self.health = Health()
        self.writes: list[tuple[float, dict]] = []
        self.read_raises: Exception | None = None
        self.write_raises: Exception | None = None
        self.errors_per_read = 0
        self.lost_per_read = 0
        self.closed = False

    def read(self, now):
        if self.read_raises is not None:
            raise self.read_raises
        self.health.frames_in += 1
        self.health.decode_errors += self.errors_per_read
        self.health.lost_cycles += self.lost_per_read
        return {
            k: Sample(v, self.stale_at if k in self.stale else now)
            for k, v in self.values.items()
            if k not in self.missing
        }

    def write(self, commands, now):
        if self.write_raises is not None:
            raise self.write_raises
        self.health.frames_out += 1
        self.writes.append((now, dict(commands)))

    def close(self):
        self.closed = True


class FakeController:
    """u = gain·(x_d − x1) + integral; records calls and resets. `cost` advances a fake clock
    per update (work), `output` overrides the returned value."""

    def __init__(self, gain=2.0, clock=None, cost=0.0, n=1):
        self.gain = gain
        self.clock = clock
        self.cost = cost
        self.n = n
        self.integral = 0.0
        self.resets = 0
        self.calls: list[tuple[list, tuple]] = []
        self.output = None
        self.raises = None
        self.cost_at: dict[int, float] = {}

    def update(self, x, ref):
        if self.clock is not None:
            self.clock.advance(self.cost_at.get(len(self.calls), self.cost))
        self.calls.append((list(x), tuple(ref)))
        if self.raises is not None:
            raise self.raises
        if self.output is not None:
            return list(self.output)
        self.integral += 0.1
        return [self.gain * (ref[0] - x[0]) + self.integral] * self.n

    def reset(self):
        self.resets += 1
        self.integral = 0.0

    def diagnostics(self):
        return {"integral": self.integral}

    def snapshot(self):
        return ((), (), (self.integral,), ())


def make_axis(
    name="a",
    bus=None,
    controller=None,
    *,
    limits=(-10.0, 10.0),
    safe=0.5,
    max_age=0.05,
    group=None,
    autostart=True,
    safety=None,
    ref=None,
):
    bus = bus if bus is not None else FakeBus()
    controller = controller if controller is not None else FakeController()
    return AxisPorts(
        name=name,
        bus=bus,
        state=lambda s: [s["position"].value, s["velocity"].value],
        controller=controller,
        reference=ref or (lambda t: (1.0, 0.0, 0.0)),
        commands=["voltage"],
        u_min=[limits[0]],
        u_max=[limits[1]],
        safe={"voltage": safe},
        max_age={"position": max_age, "velocity": max_age},
        group=group,
        autostart=autostart,
        safety=safety or SafetyConfig(),
    )


def make_loop(axes, rate=1000.0, clock=None, sinks=(), **cfg):
    clock = clock or FakeClock()
    cfg.setdefault("spin_s", 50e-6)
    return Loop(axes, LoopConfig(rate_hz=rate, **cfg), clock=clock, sinks=list(sinks)), clock


class Driver:
    """Runs a loop cycle by cycle (max_cycles steps) on a fake clock, with a hook per cycle."""

    def __init__(self, axes, **cfg):
        self.clock = FakeClock(start=100.0)
        self.sink = ListSink()
        self.hooks = {}
        self.loop = Loop(
            axes,
            LoopConfig(rate_hz=1000.0, spin_s=0.0, **cfg),
            clock=self.clock,
            sinks=[self.sink],
            idle_hooks=[self._hook],
        )
        self.n = 0

    def _hook(self, next_deadline):
        self.n += 1
        h = self.hooks.pop(self.n, None)
        if h:
            h()

    def run(self, cycles):
        self.loop.run(max_cycles=cycles)

    def states(self, axis):
        return [r["axes"][axis]["state"] for r in self.sink.of("cycle")]

    def faults(self, axis):
        return [r["axes"][axis]["fault"] for r in self.sink.of("cycle")]


@contextlib.contextmanager
def saved_axes():
    """The axes of every matplotlib figure saved inside the block, as they were drawn: one
    dict per axes with its title, xlabel, ylabel, legend texts ([] without a legend) and
    each line's y data."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    seen: list[dict] = []
    real_save = plt.Figure.savefig

    def spy(fig, *a, **k):
        for ax in fig.axes:
            leg = ax.get_legend()
            seen.append(
                {
                    "title": ax.get_title(),
                    "xlabel": ax.get_xlabel(),
                    "ylabel": ax.get_ylabel(),
                    "legend": [t.get_text() for t in leg.get_texts()] if leg else [],
                    "lines": [ln.get_ydata() for ln in ax.get_lines()],
                }
            )
        return real_save(fig, *a, **k)

    plt.Figure.savefig = spy  # type: ignore[method-assign]
    try:
        yield seen
    finally:
        plt.Figure.savefig = real_save  # type: ignore[method-assign]
