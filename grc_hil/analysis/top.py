"""`grc-hil top`: a terminal dashboard of every daemon it sees over Zenoh.

Subscribes to `grc/**` (or `grc/<node>/**`), keeps the latest state, command and loop
payload per node and axis, and redraws with plain ANSI escapes. Per axis: each state with
measured, desired and tracking error; commands against their limits with a bar and a SAT
flag; chi_hat; per node: loop timing, overruns, missed cycles, hand-off drops and the last
event. `--once` waits for data, prints one snapshot (with the nodes' status replies) and exits.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from typing import Any


def _f(v: Any, w: int = 9) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-".rjust(w)
    if isinstance(v, (int, float)):
        return f"{v:{w}.4g}"
    return str(v).rjust(w)


def _bar(v: float | None, lo: float, hi: float, width: int = 20) -> str:
    if v is None or not (hi > lo):
        return "[" + " " * width + "]"
    pos = int(round((min(max(v, lo), hi) - lo) / (hi - lo) * (width - 1)))
    cells = ["-"] * width
    if lo < 0 < hi:
        cells[int(round((0 - lo) / (hi - lo) * (width - 1)))] = "|"
    cells[pos] = "#"
    return "[" + "".join(cells) + "]"


class Dashboard:
    """Latest payloads per node/axis and their rendering; fed from Zenoh callbacks."""

    def __init__(self) -> None:
        self.nodes: dict[str, dict[str, Any]] = {}
        self.status: dict[str, dict] = {}
        self.received = 0
        self.bad = 0
        self._lock = threading.Lock()

    def ingest(self, key: str, payload: bytes) -> None:
        parts = key.split("/")
        if len(parts) < 3 or parts[0] != "grc":
            return
        try:
            msg = json.loads(payload)
        except ValueError:
            self.bad += 1
            return
        if not isinstance(msg, dict):
            self.bad += 1
            return
        with self._lock:
            self.received += 1
            node = self.nodes.setdefault(parts[1], {"axes": {}, "loop": None, "events": []})
            if len(parts) == 3 and parts[2] == "loop":
                node["loop"] = msg
            elif len(parts) == 3 and parts[2] == "events":
                node["events"] = (node["events"] + [msg])[-5:]
            elif len(parts) == 4 and parts[3] in ("state", "command"):
                node["axes"].setdefault(parts[2], {})[parts[3]] = msg

    def render(self) -> str:
        with self._lock:
            out = [
                f"grc-hil top  {time.strftime('%H:%M:%S')}  nodes: {len(self.nodes)}  "
                f"messages: {self.received}"
            ]
            if not self.nodes:
                out.append("(no telemetry yet: is a daemon publishing on this Zenoh network?)")
            for name in sorted(self.nodes):
                node = self.nodes[name]
                st = self.status.get(name, {})
                mode = st.get("state") if isinstance(st.get("state"), str) else ""
                out.append("")
                out.append(f"== node {name} {mode}".rstrip())
                lp = node["loop"]
                if lp:
                    tel = lp.get("telemetry") or {}
                    out.append(
                        f"   loop  cycle {lp.get('cycle')}  total {_f(lp.get('total_us'), 6)} µs  "
                        f"(read {_f(lp.get('read_us'), 5)} update {_f(lp.get('update_us'), 5)} "
                        f"write {_f(lp.get('write_us'), 5)} publish {_f(lp.get('publish_us'), 5)})  "
                        f"wake {_f(lp.get('wake_us'), 6)} µs  overruns {lp.get('overruns', 0)}  "
                        f"missed {lp.get('missed', 0)}  drops {json.dumps(lp.get('drops') or {})}"
                        + (f"  zenoh dropped {tel.get('dropped', 0)}" if tel else "")
                    )
                for axis in sorted(node["axes"]):
                    a = node["axes"][axis]
                    s = a.get("state") or {}
                    out.append(f"   axis {axis}  mode {s.get('mode', '-')}  cycle {s.get('cycle', '-')}")
                    names = s.get("state_names") or [f"x{j + 1}" for j in range(len(s.get("x") or []))]
                    units = s.get("units") or [""] * len(names)
                    if names:
                        out.append(f"     {'state':<12}{'x':>11}{'x_d':>11}{'e':>11}  unit")
                    for j, n in enumerate(names):

                        def g(k, j=j, s=s):
                            v = s.get(k) or []
                            return v[j] if j < len(v) else None

                        out.append(
                            f"     {n:<12}{_f(g('x'), 11)}{_f(g('x_d'), 11)}{_f(g('e'), 11)}  "
                            f"{units[j] if j < len(units) else ''}"
                        )
                    chi = s.get("chi_hat")
                    if chi:
                        out.append("     chi_hat " + " ".join(_f(v, 9) for v in chi))
                    c = a.get("command") or {}
                    for n, v in (c.get("commands") or {}).items():
                        lim = (c.get("limits") or {}).get(n) or [None, None]
                        sat = (c.get("saturated") or {}).get(n)
                        lo, hi = (lim + [None, None])[:2]
                        bar = _bar(v, lo, hi) if lo is not None and hi is not None else ""
                        out.append(
                            f"     cmd {n:<8}{_f(v, 9)}  [{_f(lo, 6)}, {_f(hi, 6)}] {bar}"
                            f"{'  SAT' if sat else ''}"
                        )
                    sat_u = s.get("saturated") or []
                    if any(sat_u):
                        out.append(f"     saturated inputs: {[i for i, b in enumerate(sat_u) if b]}")
                for ev in node["events"][-3:]:
                    out.append(f"   event [{ev.get('level')}] {ev.get('code')}: {ev.get('message')}")
            return "\n".join(out)


def run_top(
    config: Any, node: str = "*", once: bool = False, wait: float = 3.0, interval: float = 0.5, out=None
) -> int:
    """Subscribe and draw; with `once`, print one snapshot after `wait` seconds (or first full data)."""
    import zenoh

    from grc_hil.telemetry.zenoh import load_zenoh_config, query_status

    out = out or sys.stdout
    dash = Dashboard()
    session = zenoh.open(load_zenoh_config(config))
    try:
        sub = session.declare_subscriber(
            f"grc/{node}/**", lambda s: dash.ingest(str(s.key_expr), s.payload.to_bytes())
        )
        if once:
            end = time.monotonic() + wait
            while time.monotonic() < end:
                time.sleep(0.05)
                with dash._lock:
                    ready = dash.nodes and all(
                        n["loop"]
                        and n["axes"]
                        and all("state" in a and "command" in a for a in n["axes"].values())
                        for n in dash.nodes.values()
                    )
                if ready:
                    time.sleep(min(0.2, max(0.0, end - time.monotonic())))
                    break
            dash.status = query_status(session, node, timeout=min(2.0, wait))
            out.write(dash.render() + "\n")
            out.flush()
            sub.undeclare()
            return 0 if dash.nodes else 1
        last_status = 0.0
        while True:
            if time.monotonic() - last_status > 2.0:
                dash.status = query_status(session, node, timeout=0.5)
                last_status = time.monotonic()
            out.write("\x1b[H\x1b[2J" + dash.render() + "\n")
            out.flush()
            time.sleep(interval)
    finally:
        session.close()
