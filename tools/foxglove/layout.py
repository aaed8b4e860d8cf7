"""A Foxglove layout for the channels of a daemon config or of `grc-hil sim PROFILE`.

    python tools/foxglove/layout.py systemd/grc-hil.yaml --out tools/foxglove/grc-hil-layout.json
    python tools/foxglove/layout.py --profile pmsm_linear_eda --out sim-layout.json

Message paths follow the payloads (grc_hil.state/2: vectors keyed by state name, χ̂ by
control name u0, u1, …). Per axis: measured vs desired of the first two states, the tracking errors e, the commands
(the profile's names) and the adaptive gains chi_hat (with each integral layer's, e.g.
`chi_hat.ui4`, and a plot of the layers' z_I and Sat(u_I)); for the node: the loop's cycle and
wake-up times and the overrun and missed counters, the raw loop record, and the events
(`/grc/events`, foxglove.Log) in a Log panel. The same layout opens a recorded MCAP file
and the live view (`telemetry.foxglove`), whose topics are the same. Import it in Foxglove
with Layouts → Import from file.
"""

from __future__ import annotations

import argparse
import json
import sys


def _plot(title: str, paths: list[tuple[str, str]]) -> dict:
    return {
        "title": title,
        "paths": [
            {"value": v, "label": label, "enabled": True, "timestampMethod": "receiveTime"}
            for v, label in paths
        ],
        "showXAxisLabels": True,
        "showYAxisLabels": True,
        "showLegend": True,
        "legendDisplay": "floating",
        "isSynced": True,
        "xAxisVal": "timestamp",
    }


def _split(items: list, direction: str):
    """A balanced mosaic tree of panel ids."""
    if len(items) == 1:
        return items[0]
    mid = len(items) // 2
    return {
        "first": _split(items[:mid], "column" if direction == "row" else "row"),
        "second": _split(items[mid:], "column" if direction == "row" else "row"),
        "direction": direction,
        "splitPercentage": 100.0 * mid / len(items),
    }


def _layers(prof) -> list[str]:
    """The names of the integral layers GRC runs for a profile (its `integral_layers`; none in the
    literal form), as the state channel names them."""
    from grc_hil.control import make_controller

    ctl = make_controller("grc", prof.control, dict(prof.tuning.get("grc", {})), source=prof.source)
    return [n for n, _, _ in ctl.integral_layers]


def layout(axes: list[tuple[str, object]]) -> dict:
    """`axes`: (axis name, Profile) pairs."""
    config: dict = {}
    columns = []
    for name, prof in axes:
        spec = prof.control
        st = spec.states
        topic = f"/grc/{name}/state"
        ids = []

        def add(kind: str, cfg: dict, ids=ids, name=name) -> None:
            pid = f"{kind}!{name}{len(ids)}"
            config[pid] = cfg
            ids.append(pid)

        for j in range(min(2, len(st))):
            unit = f" [{st[j].unit}]" if st[j].unit else ""
            add(
                "Plot",
                _plot(
                    f"{name}: {st[j].name}{unit}",
                    [
                        (f"{topic}.x_d.{st[j].name}", f"{st[j].name} desired"),
                        (f"{topic}.x.{st[j].name}", f"{st[j].name} measured"),
                    ],
                ),
            )
        add(
            "Plot",
            _plot(
                f"{name}: tracking errors e",
                [(f"{topic}.e.{s.name}", f"e {s.name} [{s.unit}]") for s in st],
            ),
        )
        units = {spec.command_of(v): spec.controls[v].unit for v in spec.real_inputs}
        add(
            "Plot",
            _plot(
                f"{name}: commands",
                [(f"/grc/{name}/command.commands.{c}", f"{c} [{u}]") for c, u in units.items()],
            ),
        )
        layers = _layers(prof)
        add(
            "Plot",
            _plot(
                f"{name}: chi_hat (eq. 22)",
                [(f"{topic}.chi_hat.u{c.v}", f"chi_hat_{c.v}") for c in spec.controls]
                + [(f"{topic}.chi_hat.{n}", f"chi_hat_{n}") for n in layers],
            ),
        )
        if layers:
            add(
                "Plot",
                _plot(
                    f"{name}: integral layers z_I, Sat(u_I)",
                    [
                        p
                        for n in layers
                        for p in ((f"{topic}.z.{n}", f"z_{n}"), (f"{topic}.u_sat.{n}", f"Sat({n})"))
                    ],
                ),
            )
        columns.append(_split(ids, "column"))
    node = []
    config["Plot!loop"] = _plot(
        "loop: cycle and wake-up [µs]",
        [("/grc/loop.total_us", "cycle total µs"), ("/grc/loop.wake_us", "wake-up µs")],
    )
    config["Plot!counters"] = _plot(
        "loop: overruns, missed", [("/grc/loop.overruns", "overruns"), ("/grc/loop.missed", "missed")]
    )
    config["RawMessages!loop"] = {
        "topicPath": "/grc/loop",
        "diffEnabled": False,
        "diffMethod": "custom",
        "diffTopicPath": "",
        "showFullMessageForDiff": False,
    }
    config["RosOut!events"] = {"topicToRender": "/grc/events", "searchTerms": [], "minLogLevel": 1}
    node = ["Plot!loop", "Plot!counters", "RawMessages!loop", "RosOut!events"]
    columns.append(_split(node, "column"))
    return {
        "configById": config,
        "globalVariables": {},
        "userNodes": {},
        "playbackConfig": {"speed": 1},
        "layout": _split(columns, "row"),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", nargs="?", help="daemon config (its axes and their profiles)")
    ap.add_argument(
        "--profile", action="append", default=[], help="a sim's profile (its axis has the profile's name)"
    )
    ap.add_argument("--out", help="write here (default: stdout)")
    args = ap.parse_args(argv)
    from grc_hil.config.profile import load_profile
    from grc_hil.errors import GrcHilError

    try:
        axes = []
        if args.config:
            from grc_hil.config.daemon import load_config

            axes += [(a.name, a.profile) for a in load_config(args.config).axes]
        for p in args.profile:
            prof = load_profile(p)
            axes.append((prof.name, prof))
    except GrcHilError as exc:
        print(f"layout: error: {exc}", file=sys.stderr)
        return 2
    if not axes:
        ap.error("give a config or --profile")
    text = json.dumps(layout(axes), indent=2, ensure_ascii=False) + "\n"
    if args.out:
        with open(args.out, "w", encoding="utf-8") as f:
            f.write(text)
    else:
        sys.stdout.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
