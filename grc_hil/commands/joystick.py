"""`grc-hil joystick`: record a joystick session from a device, inspect or replay a file.

grc-hil joystick record /dev/input/js0 --out run1.jsonl [--duration 60] [--rate 100]
grc-hil joystick record /dev/input/js0 --out run1.js --format raw
grc-hil joystick record j1939:socketcan:channel=can0 --out run1.jsonl [--source-address 0x13]
grc-hil joystick show run1.jsonl [--axis 1 --invert --v-max 2 --a-max 8 --enable-button 0] [--json]
"""

from __future__ import annotations

import json
import math
import os
import select
import sys
import time

from grc_hil.errors import InputError
from grc_hil.files import check_output

NAME = "joystick"
HELP = "record a joystick session from a device, or show / replay a recorded session"


def add_arguments(p) -> None:
    sub = p.add_subparsers(dest="joystick_command", metavar="ACTION", required=True)
    r = sub.add_parser(
        "record",
        help="record a session from a js/evdev device or a J1939 bus",
        description="Record until --duration or Ctrl-C. DEVICE: /dev/input/jsN, "
        "/dev/input/eventN, or j1939:<interface>:channel=<name>",
    )
    r.add_argument("device")
    r.add_argument("--out", required=True, help="output file (.jsonl session, or raw js_event records)")
    r.add_argument(
        "--format",
        choices=("jsonl", "raw"),
        default=None,
        help="jsonl (default) or raw js_event records (js devices only); default from "
        "the file name: .jsonl/.json → jsonl, else raw for js devices",
    )
    r.add_argument("--duration", type=float, default=None, help="seconds (default: until Ctrl-C)")
    r.add_argument("--rate", type=float, default=100.0, help="poll rate for jsonl, Hz (default 100)")
    r.add_argument("--source-address", default=None, help="J1939 source address filter (e.g. 0x13)")
    r.add_argument("--json", action="store_true", help="print one JSON summary object")
    s = sub.add_parser(
        "show",
        help="summarise a session file; with shaping options, replay it "
        "through the reference shaping and report the result",
    )
    s.add_argument("file")
    s.add_argument("--axis", type=int, default=None)
    s.add_argument("--invert", action="store_true")
    s.add_argument("--dead-band", type=float, default=0.05)
    s.add_argument("--expo", type=float, default=0.0)
    s.add_argument("--v-max", type=float, default=None, help="velocity at full stroke: enables the replay")
    s.add_argument("--a-max", type=float, default=None, help="acceleration bound (default 4·v_max)")
    s.add_argument("--deadman-ms", type=float, default=200.0)
    s.add_argument("--enable-button", default="none")
    s.add_argument("--rate", type=float, default=1000.0, help="replay cycle rate, Hz (default 1000)")
    s.add_argument("--json", action="store_true", help="print one JSON object")


def run(args) -> int:
    if args.joystick_command == "record":
        return _record(args)
    return _show(args)


# -- show --------------------------------------------------------------------------------------


def _show(args) -> int:
    from grc_hil.inputs.session import FileJoystickSource, load_session

    sess = load_session(args.file)
    ev = sess.events
    out = {
        "file": sess.path,
        "format": sess.format,
        "axes": sess.n_axes,
        "buttons": sess.n_buttons,
        "snapshots": len(ev),
        "duration_s": round(sess.duration, 6),
        "axis_min": [min(e.axes[i] for e in ev) for i in range(sess.n_axes)],
        "axis_max": [max(e.axes[i] for e in ev) for i in range(sess.n_axes)],
        "button_pressed_fraction": _pressed(ev, sess.n_buttons, sess.duration),
        "lost": sum(e.lost for e in ev),
        "non_ok_status": sum(any(s != "ok" for s in e.status) for e in ev),
    }
    for k in ("rate_hz", "device", "note", "seed"):
        if k in sess.header:
            out[k] = sess.header[k]
    if args.v_max is not None:
        from grc_hil.inputs.config import parse_joystick_config
        from grc_hil.inputs.reference import JoystickReference

        if not 0 < args.rate <= 10_000:
            raise InputError(f"--rate must be within (0, 10000] Hz, got {args.rate:g}")
        eb = args.enable_button
        eb = None if str(eb).lower() == "none" else _int(eb, "--enable-button")
        cfg = {
            "axis": args.axis if args.axis is not None else 0,
            "invert": args.invert,
            "dead_band": args.dead_band,
            "expo": args.expo,
            "v_max": args.v_max,
            "a_max": args.a_max if args.a_max is not None else 4 * args.v_max,
            "deadman_ms": args.deadman_ms,
            "enable_button": eb,
            "source": {"kind": "file", "path": sess.path},
        }
        jc = parse_joystick_config(cfg, "command line", "joystick")
        ref = JoystickReference(FileJoystickSource(sess, t0=0.0), jc.params)
        dt = 1.0 / args.rate
        n = int(math.ceil((sess.duration + 1.0) / dt))
        v_pk = a_pk = 0.0
        deadman_cycles: dict[str, int] = {}
        x = 0.0
        ref.start(0.0)
        for step in range(1, n + 1):
            x, v, a = ref.sample(step * dt)
            v_pk, a_pk = max(v_pk, abs(v)), max(a_pk, abs(a))
            r = ref.deadman
            if r:
                deadman_cycles[r] = deadman_cycles.get(r, 0) + 1
        out["replay"] = {
            "rate_hz": args.rate,
            "cycles": n,
            "x_d_end": x,
            "peak_xd_dot": v_pk,
            "peak_xd_ddot": a_pk,
            "deadman_s": {k: c * dt for k, c in deadman_cycles.items()},
            "deadman_trips": ref.shaper.diagnostics()["deadman_trips"],
        }
    if args.json:
        print(json.dumps(out))
    else:
        for k, v in out.items():
            print(f"{k:24s} {v}")
    return 0


def _pressed(ev, n_buttons, duration):
    if duration <= 0:
        return [float(ev[-1].buttons[i]) for i in range(n_buttons)]
    frac = [0.0] * n_buttons
    for a, b in zip(ev, ev[1:]):
        for i in range(n_buttons):
            if a.buttons[i]:
                frac[i] += b.t - a.t
    return [round(f / duration, 4) for f in frac]


def _int(v, name) -> int:
    try:
        return int(v, 0) if isinstance(v, str) else int(v)
    except ValueError:
        raise InputError(f"{name}: not an integer: {v!r}") from None


# -- record ------------------------------------------------------------------------------------


def _record(args) -> int:
    dev = args.device
    kind = "j1939" if dev.startswith("j1939:") else ("evdev" if "/event" in dev else "js")
    fmt = args.format or ("jsonl" if args.out.endswith((".jsonl", ".json")) or kind != "js" else "raw")
    if fmt == "raw" and kind != "js":
        raise InputError("--format raw records js_event records: only from a /dev/input/jsN device")
    if args.duration is not None and not 0 < args.duration <= 1e6:
        raise InputError(f"--duration must be within (0, 1e6] s, got {args.duration:g}")
    if not 0 < args.rate <= 10_000:
        raise InputError(f"--rate must be within (0, 10000] Hz, got {args.rate:g}")
    check_output(args.out, "--out")
    if fmt == "raw":
        summary = _record_raw(dev, args.out, args.duration)
    else:
        summary = _record_jsonl(kind, dev, args)
    if args.json:
        print(json.dumps(summary))
    else:
        print(
            f"recorded {summary['out']}: {summary.get('snapshots', summary.get('records'))} "
            f"{'snapshots' if 'snapshots' in summary else 'records'}, {summary['duration_s']:.1f} s",
            file=sys.stderr,
        )
    return 0


def _record_raw(dev: str, out: str, duration: float | None) -> dict:
    from grc_hil.inputs.jsdev import RECORD

    try:
        fd = os.open(dev, os.O_RDONLY | os.O_NONBLOCK)
    except OSError as exc:
        raise InputError(f"{dev}: cannot open joystick device: {exc.strerror}") from None
    t0 = time.monotonic()
    n = 0
    rest = b""
    try:
        with open(out, "wb") as f:
            while duration is None or time.monotonic() - t0 < duration:
                r, _, _ = select.select([fd], [], [], 0.1)
                if not r:
                    continue
                try:
                    data = os.read(fd, RECORD * 64)
                except BlockingIOError:
                    continue
                except OSError as exc:
                    print(f"grc-hil joystick: {dev}: {exc.strerror}; recording stopped", file=sys.stderr)
                    break
                if not data:
                    break
                buf = rest + data
                cut = len(buf) - len(buf) % RECORD  # whole records only
                f.write(buf[:cut])
                f.flush()
                rest = buf[cut:]
                n += cut // RECORD
    except KeyboardInterrupt:
        pass
    finally:
        os.close(fd)
    return {"out": out, "format": "js_event", "records": n, "duration_s": time.monotonic() - t0}


def _record_jsonl(kind: str, dev: str, args) -> dict:
    from grc_hil.inputs.config import make_source
    from grc_hil.inputs.session import header, snapshot_line

    if kind == "j1939":
        src_cfg = {
            "kind": "j1939",
            "bus": dev[len("j1939:") :],
            "source_address": _int(args.source_address, "--source-address") if args.source_address else None,
        }
    else:
        src_cfg = {"kind": kind, "device": dev}
    source = make_source(src_cfg, origin="command line", keypath="device")
    period = 1.0 / args.rate
    t0 = time.monotonic()
    n = 0
    last = None
    lost = False
    n_axes = n_buttons = None
    try:
        with open(args.out, "w", encoding="utf-8") as f:
            while args.duration is None or time.monotonic() - t0 < args.duration:
                now = time.monotonic()
                st = source.poll(now)
                if st is not None:
                    if n_axes is None:
                        n_axes, n_buttons = len(st.axes), len(st.buttons)
                        f.write(
                            json.dumps(
                                header(
                                    n_axes,
                                    n_buttons,
                                    rate_hz=args.rate,
                                    device=dev,
                                    recorded=time.strftime("%Y-%m-%dT%H:%M:%S%z"),
                                ),
                                separators=(",", ":"),
                            )
                            + "\n"
                        )
                    axes = _fit(
                        [a if isinstance(a, (int, float)) and math.isfinite(a) else 0.0 for a in st.axes],
                        n_axes,
                        0.0,
                    )
                    axes = [max(-1.0, min(1.0, a)) for a in axes]
                    buttons = _fit([b is True for b in st.buttons], n_buttons, False)
                    status = _fit(list(st.axis_status) or ["ok"] * n_axes, n_axes, "not_available")
                    stale = now - st.stamp > max(3 * period, 0.25)
                    snap = (axes, buttons, status)
                    if stale and not lost:
                        f.write(json.dumps({"t": round(now - t0, 6), "lost": True}) + "\n")
                        n += 1
                    elif not stale and (snap != last or lost):
                        f.write(snapshot_line(now - t0, axes, buttons, status) + "\n")
                        n += 1
                        last = snap
                    lost = stale
                time.sleep(max(0.0, period - (time.monotonic() - now)))
    except KeyboardInterrupt:
        pass
    finally:
        source.close()
    if n_axes is None:
        try:
            os.remove(args.out)  # no header was written: leave no file that cannot be loaded
        except OSError:
            pass
        raise InputError(f"{dev}: no input received; nothing recorded in {args.out}")
    return {
        "out": args.out,
        "format": "jsonl",
        "snapshots": n,
        "duration_s": time.monotonic() - t0,
        "input": source.health.as_dict(),
    }


def _fit(lst, n, fill):
    return (lst + [fill] * n)[:n]
