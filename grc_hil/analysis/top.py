"""`grc-hil top`: a terminal dashboard of every daemon it sees over Zenoh.

Built on Textual (keys, terminal size, redraw) with Rich text: Textual is maintained, handles
raw keys and resizes itself, and its Input gives the filter line without hand-written
terminal code; Rich renders the same view for `--once`.

Subscribes to `grc/<node>/**` and to the nodes' liveliness tokens (`grc/<node>/alive`), keeps
the latest state, command and loop payload per node and axis plus a short history, and
shows, per node: its state (colour by state), whether it is alive or gone (its liveliness
token ended: a killed daemon), the loop's timing with overruns and missed cycles and a
sparkline of the cycle time; per axis: its mode, the fault reason and how long ago it
latched, each state with measured, desired and tracking error, commands against their
limits with a bar and SAT, chi_hat, each integral layer's z_I, chi_hat_I, u_I and Sat(u_I)
with SAT (a law with integral layers, e.g. pmsm_linear_eda), and sparklines of the tracking error of the profile's
`error_state` (position x1, or the wheel's ground speed x2) and the first command; the last
events. Every line is cut to the terminal's width, never wrapped.

Keys: `q` quits; `r` asks every faulted axis on the shown nodes for a reset
(`grc/<node>/reset`; the daemon, and the network's access control, decide, and a refusal
is shown with its reason); `f` filters nodes and axes by a substring (`node` or
`node/axis`), Enter applies, Escape closes, an empty filter shows all.
"""

from __future__ import annotations

import json
import math
import sys
import threading
import time
from collections import deque
from collections.abc import Iterable
from typing import Any

HISTORY = 240  # samples kept per sparkline
STALE_S = 3.0  # no message for this long: the node's data is shown as stale
SPARKS = "▁▂▃▄▅▆▇█"
STYLE = {
    "RUNNING": "bold green",
    "READY": "bold cyan",
    "INIT": "bold yellow",
    "STARTING": "bold yellow",
    "SAFE": "bold yellow",
    "STOPPING": "bold magenta",
    "FAULT": "bold white on red",
    "GONE": "bold white on grey37",
}
LEVEL_STYLE = {"error": "red", "fatal": "bold red", "warning": "yellow", "info": "", "debug": "dim"}


def _f(v: Any, w: int = 9) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-".rjust(w)
    if isinstance(v, bool):
        return str(v).rjust(w)
    if isinstance(v, (int, float)):
        return f"{v:{w}.4g}"
    return str(v).rjust(w)


def vector(msg: dict, key: str, names_key: str) -> list:
    """A state vector as a list: keyed by name (grc_hil.state/2) in the order of
    msg[names_key], or an array as it is."""
    v = msg.get(key)
    if isinstance(v, dict):
        names = msg.get(names_key) or list(v)
        return [v.get(n) for n in names]
    return list(v or [])


def _num(v: Any) -> float | None:
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        return None
    return float(v) if math.isfinite(v) else None


def _bar(v: float | None, lo: float, hi: float, width: int = 20) -> str:
    if v is None or not (hi > lo):
        return "[" + " " * width + "]"
    pos = int(round((min(max(v, lo), hi) - lo) / (hi - lo) * (width - 1)))
    cells = ["-"] * width
    if lo < 0 < hi:
        cells[int(round((0 - lo) / (hi - lo) * (width - 1)))] = "|"
    cells[pos] = "#"
    return "[" + "".join(cells) + "]"


def sparkline(values: Iterable[float | None], width: int) -> str:
    """The last `width` values as block characters scaled to their own min..max (a gap
    for a missing value, mid-height for a constant)."""
    vals = list(values)[-width:] if width > 0 else []
    fin = [v for v in vals if v is not None and math.isfinite(v)]
    if not fin:
        return " " * len(vals)
    lo, hi = min(fin), max(fin)
    out = []
    for v in vals:
        if v is None or not math.isfinite(v):
            out.append(" ")
        elif hi == lo:
            out.append(SPARKS[3])
        else:
            out.append(SPARKS[int((v - lo) / (hi - lo) * (len(SPARKS) - 1) + 0.5)])
    return "".join(out)


def _ago(s: float | None) -> str:
    if s is None or not math.isfinite(s):
        return "?"
    s = max(0.0, s)
    if s < 120:
        return f"{s:.1f} s"
    if s < 7200:
        return f"{s / 60:.1f} min"
    return f"{s / 3600:.1f} h"


def event_text(ev: dict) -> str:
    """`code: message`, without repeating a code the message already names
    (`overrun: cycle …`, `RUNNING -> FAULT: stale: …`)."""
    code, msg = str(ev.get("code") or ""), str(ev.get("message") or "")
    if not code or msg.startswith(f"{code}:") or f" {code}:" in msg or msg.startswith(f"{code} "):
        return msg
    return f"{code}: {msg}"


def reset_text(node: str, axis: str, reply: dict | None) -> str:
    """One phrase for a reset reply, the daemon's words not repeated."""
    who = f"{node}/{axis}"
    if reply is None:
        return f"{who}: no reply (not allowed here, or no reset on that node)"
    text = str(reply.get("text") or "")
    if text.startswith(f"{axis}: "):
        text = text[len(axis) + 2 :]
    verdict = "reset accepted" if reply.get("accepted") else "reset refused"
    if text.startswith(verdict):
        return f"{who}: {text}"
    return f"{who}: {verdict}: {text}" if text else f"{who}: {verdict}"


def error_index(msg: dict) -> int:
    """Index of the state whose error the profile's metrics report (`error_state` of a state
    message: its name, e.g. the wheel's ground speed `v_ground`, x2); x1 where the message
    names none (a log of an older grc-hil)."""
    es, names = msg.get("error_state"), list(msg.get("state_names") or ())
    if isinstance(es, str) and es in names:
        return names.index(es)
    if isinstance(es, int) and not isinstance(es, bool) and es >= 0:
        return es
    return 0


def _vectors(msg: dict) -> dict:
    """State vectors as lists: objects keyed by name (grc_hil.state/2) in the order of
    `state_names` (x, x_d, e, z) or `u_names` (chi_hat, u, u_sat, saturated)."""
    xn, un = msg.get("state_names") or (), msg.get("u_names") or ()
    for k, names in (
        ("x", xn),
        ("x_d", xn),
        ("e", xn),
        ("z", xn),
        ("chi_hat", un),
        ("u", un),
        ("u_sat", un),
        ("saturated", un),
    ):
        v = msg.get(k)
        if isinstance(v, dict):
            msg[k] = [v.get(n) for n in names] if names else list(v.values())
    return msg


def integral_layers(msg: dict) -> list[tuple]:
    """The integral layers of a state message (grc_hil.state/2 of a law with them, e.g.
    pmsm_linear_eda): (name, z_I, chi_hat_I, u_I, Sat(u_I), saturated) per layer in the
    order of `integral_names`, read from the keyed fields (`chi_hat.ui4`); a layer's values
    are None when the message has none (not RUNNING)."""
    out = []
    for n in msg.get("integral_names") or ():
        row = [n]
        for k in ("z", "chi_hat", "u", "u_sat", "saturated"):
            v = msg.get(k)
            row.append(v.get(n) if isinstance(v, dict) else None)
        out.append(tuple(row))
    return out


def layer_label(name: str, state_names: list) -> str:
    """`ui4 i_d`: an integral layer's law `ui<j>` with the state x_j it holds, when the
    message names that state."""
    j = name[2:] if name.startswith("ui") else ""
    if j.isdigit() and 1 <= int(j) <= len(state_names):
        return f"{name} {state_names[int(j) - 1]}"
    return name


class _Axis:
    def __init__(self) -> None:
        self.state: dict = {}
        self.command: dict = {}
        self.layers: list[tuple] = []  # integral_layers() of the last state message
        self.err: deque = deque(maxlen=HISTORY)
        self.cmd: deque = deque(maxlen=HISTORY)
        self.fault_seen: float | None = None  # wall time top first saw it in FAULT
        self.names: dict[str, list] = {}  # state_names, units, u_names, integral_names last seen


class _Node:
    def __init__(self) -> None:
        self.axes: dict[str, _Axis] = {}
        self.loop: dict | None = None
        self.total: deque = deque(maxlen=HISTORY)
        self.events: deque = deque(maxlen=50)
        self.last_seen = 0.0  # monotonic time of the last message
        self.alive: bool | None = None  # liveliness: True, False (gone), None (not seen)
        self.gone_at: float | None = None  # wall time the token ended
        self.status: dict = {}
        self.status_wall = 0.0
        self.overruns_at: tuple[int, float] = (0, 0.0)  # (count, wall time it last grew)
        self.missed_at: tuple[int, float] = (0, 0.0)


class Dashboard:
    """Latest payloads per node/axis with their history; fed from Zenoh callbacks (any
    thread), rendered as Rich text lines of a given width."""

    def __init__(self) -> None:
        self.nodes: dict[str, _Node] = {}
        self.received = 0
        self.bad = 0
        self.message = ""  # the last key action's result (reset replies)
        self._lock = threading.Lock()

    def _node(self, name: str) -> _Node:
        n = self.nodes.get(name)
        if n is None:
            n = self.nodes[name] = _Node()
        return n

    # -- input (Zenoh threads) ---------------------------------------------------------------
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
            node = self._node(parts[1])
            node.last_seen = time.monotonic()
            if len(parts) == 3 and parts[2] == "loop":
                node.loop = msg
                node.total.append(_num(msg.get("total_us")))
                wall = time.time()
                for attr, k in (("overruns_at", "overruns"), ("missed_at", "missed")):
                    v = msg.get(k)
                    if isinstance(v, int) and v > getattr(node, attr)[0]:
                        setattr(node, attr, (v, wall))
            elif len(parts) == 3 and parts[2] == "events":
                node.events.append(msg)
            elif len(parts) == 4 and parts[3] in ("state", "command"):
                ax = node.axes.setdefault(parts[2], _Axis())
                if parts[3] == "state":
                    # INIT/STOPPING may name none
                    for k in ("state_names", "units", "u_names", "integral_names", "error_state"):
                        if msg.get(k):
                            ax.names[k] = msg[k]
                        elif k in ax.names:
                            msg[k] = ax.names[k]
                    ax.layers = integral_layers(msg)  # before the controls' fields become lists
                    ax.state = msg = _vectors(msg)
                    e = vector(msg, "e", "state_names")
                    j = error_index(msg)
                    ax.err.append(_num(e[j]) if j < len(e) else None)
                    if msg.get("mode") == "FAULT":
                        if ax.fault_seen is None:
                            ax.fault_seen = time.time()
                    else:
                        ax.fault_seen = None
                else:
                    ax.command = msg
                    cmds = msg.get("commands") or {}
                    ax.cmd.append(_num(next(iter(cmds.values()))) if cmds else None)

    def liveliness(self, key: str, alive: bool) -> None:
        """A node's `grc/<node>/alive` token appeared (True) or ended (False)."""
        parts = key.split("/")
        if len(parts) != 3 or parts[0] != "grc" or parts[2] != "alive":
            return
        with self._lock:
            n = self._node(parts[1])
            n.alive = alive
            n.gone_at = None if alive else time.time()

    def set_status(self, replies: dict[str, dict]) -> None:
        with self._lock:
            wall = time.time()
            for name, body in replies.items():
                n = self._node(name)
                n.status, n.status_wall = body, wall

    # -- queries -----------------------------------------------------------------------------
    @staticmethod
    def _shown(name: str, axis: str | None, flt: str) -> bool:
        if not flt:
            return True
        return flt in (name if axis is None else f"{name}/{axis}")

    def visible(self, flt: str = "") -> dict[str, list[str]]:
        """{node: [axis, ...]} that the filter shows (a node shows when it or an axis matches)."""
        out: dict[str, list[str]] = {}
        with self._lock:
            for name in sorted(self.nodes):
                axes = sorted(self.nodes[name].axes)
                if self._shown(name, None, flt):
                    out[name] = axes
                else:
                    hit = [a for a in axes if self._shown(name, a, flt)]
                    if hit:
                        out[name] = hit
        return out

    def faulted(self, flt: str = "") -> list[tuple[str, str]]:
        """(node, axis) pairs shown by the filter whose last state is FAULT, of live nodes."""
        vis = self.visible(flt)
        with self._lock:
            return [
                (n, a)
                for n, axes in vis.items()
                if self.nodes[n].alive is not False
                for a in axes
                if self.nodes[n].axes[a].state.get("mode") == "FAULT"
            ]

    def node_state(self, name: str, now: float | None = None) -> str:
        n = self.nodes[name]
        if n.alive is False:
            return "GONE"
        st = n.status.get("state")
        if isinstance(st, str) and st:
            return st
        modes = sorted({str(a.state["mode"]) for a in n.axes.values() if a.state.get("mode")})
        return ", ".join(modes) if modes else "?"

    def _fault(self, name: str, axis: str, a: _Axis, wall: float) -> tuple[str, float | None]:
        """(reason, seconds since it latched) of a faulted axis: the status reply's fault
        (aged on the daemon's clock), else the axis's last error event, else when top saw it."""
        n = self.nodes[name]
        for f in n.status.get("faults") or []:
            if isinstance(f, dict) and f.get("axis") == axis:
                reason = f"{f.get('code', '')}: {f.get('text', '')}".strip(": ")
                age = _num(f.get("age_s"))
                return reason, (age + wall - n.status_wall) if age is not None else None
        for ev in reversed(n.events):
            if ev.get("axis") == axis and ev.get("level") in ("error", "fatal"):
                since = wall - ev["wall"] if _num(ev.get("wall")) is not None else None
                return event_text(ev), since
        code = a.state.get("fault")
        reason = str(code) if isinstance(code, str) and code else "reason not yet known"
        return reason, (wall - a.fault_seen) if a.fault_seen else None

    # -- rendering ---------------------------------------------------------------------------
    def lines(self, width: int = 100, flt: str = "") -> list:
        """The view as Rich Text lines, each cut to `width` (never wrapped)."""
        from rich.text import Text

        width = max(width, 40)
        out: list = []

        def line(*parts: Any) -> Text:
            t = Text.assemble(*parts, no_wrap=True, overflow="ellipsis")
            t.truncate(width, overflow="ellipsis")
            out.append(t)
            return t

        vis = self.visible(flt)
        now, wall = time.monotonic(), time.time()
        with self._lock:
            line(
                ("grc-hil top", "bold"),
                f"  {time.strftime('%H:%M:%S')}  nodes: {len(self.nodes)}  messages: {self.received}",
                (f"  filter: {flt}" if flt else "", "bold cyan"),
                ("  q quit  r reset faulted  f filter", "dim"),
            )
            if self.message:
                line((self.message, "bold yellow"))
            if not self.nodes:
                line("(no telemetry yet: is a daemon publishing on this Zenoh network?)")
            spark_w = max(8, width - 40)
            for name, axes in vis.items():
                n = self.nodes[name]
                state = self.node_state(name)
                style = STYLE.get(state, STYLE["FAULT"] if "FAULT" in state else "bold")
                if n.alive is False:
                    life = (f"gone: liveliness ended {_ago(wall - (n.gone_at or wall))} ago", "bold red")
                elif n.last_seen and now - n.last_seen > STALE_S:
                    life = (f"stale: no data for {_ago(now - n.last_seen)}", "yellow")
                elif n.alive:
                    life = ("alive", "green")
                else:
                    life = ("", "")
                out.append(Text(""))
                line(("== node ", "bold"), (name, "bold"), " ", (state, style), "  ", life)
                lp = n.loop
                if lp:
                    over, miss = lp.get("overruns", 0), lp.get("missed", 0)
                    hot = lambda at: "bold red" if wall - at[1] < 5.0 else ""
                    tel = lp.get("telemetry") or {}
                    line(
                        f"   loop  cycle {lp.get('cycle')}  total {_f(lp.get('total_us'), 6)} µs "
                        f"(read {_f(lp.get('read_us'), 5)} update {_f(lp.get('update_us'), 5)} "
                        f"write {_f(lp.get('write_us'), 5)})  wake {_f(lp.get('wake_us'), 6)} µs"
                    )
                    line(
                        "   ",
                        (f"overruns {over}", hot(n.overruns_at)),
                        "  ",
                        (f"missed {miss}", hot(n.missed_at)),
                        f"  late {lp.get('late', 0)}",
                        f"  drops {json.dumps(lp.get('drops') or {})}"
                        + (f"  zenoh dropped {tel.get('dropped', 0)}" if tel else ""),
                    )
                    fin = [v for v in n.total if v is not None]
                    if fin:
                        line(
                            f"   cycle µs {min(fin):7.4g}..{max(fin):<7.4g} ",
                            (sparkline(n.total, spark_w), "cyan"),
                        )
                for axis in axes:
                    a = n.axes[axis]
                    s = a.state
                    mode = str(s.get("mode", "-"))
                    parts: list = [
                        f"   axis {axis}  mode ",
                        (mode, STYLE.get(mode, "bold")),
                        f"  cycle {s.get('cycle', '-')}",
                    ]
                    if mode == "FAULT":
                        reason, since = self._fault(name, axis, a, wall)
                        parts += ["  ", (f"{reason} (latched {_ago(since)} ago)", "bold red")]
                    line(*parts)
                    names = s.get("state_names") or [f"x{j + 1}" for j in range(len(vector(s, "x", "")))]
                    units = s.get("units") or [""] * len(names)
                    if names:
                        line((f"     {'state':<12}{'x':>11}{'x_d':>11}{'e':>11}  unit", "dim"))
                    for j, nm in enumerate(names):

                        def g(k: str, j: int = j, s: dict = s) -> Any:
                            v = vector(s, k, "state_names")
                            return v[j] if j < len(v) else None

                        line(
                            f"     {nm:<12}{_f(g('x'), 11)}{_f(g('x_d'), 11)}{_f(g('e'), 11)}  "
                            f"{units[j] if j < len(units) else ''}"
                        )
                    chi = vector(s, "chi_hat", "u_names")
                    if chi:
                        line("     chi_hat " + " ".join(_f(v, 9) for v in chi))
                    layers = [r for r in a.layers if any(v is not None for v in r[1:5])]
                    if layers:
                        hdr = f"     {'integral':<12}{'z_I':>11}{'chi_hat_I':>11}{'u_I':>11}{'Sat(u_I)':>11}"
                        line((hdr, "dim"))
                    for nm, zi, ci, ui, usi, sat in layers:
                        line(
                            f"     {layer_label(nm, names):<12}{_f(zi, 11)}{_f(ci, 11)}{_f(ui, 11)}"
                            f"{_f(usi, 11)}",
                            ("  SAT" if sat else "", "bold red"),
                        )
                    c = a.command
                    for cn, v in (c.get("commands") or {}).items():
                        lim = (c.get("limits") or {}).get(cn) or [None, None]
                        sat = (c.get("saturated") or {}).get(cn)
                        lo, hi = (list(lim) + [None, None])[:2]
                        bar = (
                            _bar(_num(v), lo, hi, max(10, min(30, width - 60)))
                            if lo is not None and hi is not None
                            else ""
                        )
                        line(
                            f"     cmd {cn:<8}{_f(v, 9)}  [{_f(lo, 6)}, {_f(hi, 6)}] {bar}",
                            ("  SAT" if sat else "", "bold red"),
                        )
                    j = error_index(s)
                    if a.err and names:
                        en = names[j] if j < len(names) else f"x{j + 1}"
                        unit = units[j] if j < len(units) else ""
                        fin = [v for v in a.err if v is not None]
                        rng = f"{min(fin):.3g}..{max(fin):.3g} {unit}" if fin else "-"
                        line(f"     e {en:<10} ", (sparkline(a.err, spark_w), "magenta"), f" {rng}")
                    if a.cmd and c.get("commands"):
                        cn = next(iter(c["commands"]))
                        fin = [v for v in a.cmd if v is not None]
                        rng = f"{min(fin):.3g}..{max(fin):.3g}" if fin else "-"
                        line(f"     cmd {cn:<8} ", (sparkline(a.cmd, spark_w), "blue"), f" {rng}")
                for ev in list(n.events)[-3:]:
                    lvl = str(ev.get("level", ""))
                    tt = _num(ev.get("t"))
                    when = f"t+{tt:.3f} s " if tt is not None else ""
                    who = f"{ev['axis']}: " if ev.get("axis") else ""
                    line(f"   event {when}", (f"[{lvl}] {who}{event_text(ev)}", LEVEL_STYLE.get(lvl, "")))
        return out

    def render(self, width: int = 100, flt: str = "", color: bool = False) -> str:
        """The view as text of at most `width` columns (ANSI colours with `color`)."""
        import io

        from rich.console import Console

        buf = io.StringIO()
        con = Console(file=buf, width=width, force_terminal=color, color_system="standard" if color else None)
        for t in self.lines(width, flt):
            con.print(t, soft_wrap=False)
        return buf.getvalue().rstrip("\n")


def _session(config: Any, dash: Dashboard, node: str):
    import zenoh

    from grc_hil.telemetry.zenoh import load_zenoh_config

    session = zenoh.open(load_zenoh_config(config))
    decls = [
        session.declare_subscriber(
            f"grc/{node}/**", lambda s: dash.ingest(str(s.key_expr), s.payload.to_bytes())
        ),
        session.liveliness().declare_subscriber(
            f"grc/{node}/alive",
            lambda s: dash.liveliness(str(s.key_expr), s.kind == zenoh.SampleKind.PUT),
            history=True,
        ),
    ]
    return session, decls


def run_top(
    config: Any, node: str = "*", once: bool = False, wait: float = 3.0, interval: float = 0.5, out=None
) -> int:
    """With `once`, print one snapshot after `wait` seconds (or first full data) and exit
    (1 if nothing was seen); else the interactive dashboard until `q`."""
    from grc_hil.telemetry.zenoh import query_status

    out = out or sys.stdout
    dash = Dashboard()
    session, decls = _session(config, dash, node)
    try:
        if once:
            end = time.monotonic() + wait
            while time.monotonic() < end:
                time.sleep(0.05)
                with dash._lock:
                    ready = dash.nodes and all(
                        n.loop and n.axes and all(a.state and a.command for a in n.axes.values())
                        for n in dash.nodes.values()
                    )
                if ready:
                    time.sleep(min(0.2, max(0.0, end - time.monotonic())))
                    break
            dash.set_status(query_status(session, node, timeout=min(2.0, wait)))
            import shutil

            width = shutil.get_terminal_size((120, 40)).columns if out.isatty() else 120
            out.write(dash.render(width, color=out.isatty()) + "\n")
            out.flush()
            return 0 if dash.nodes else 1
        import os

        # the terminal's own size, and its resizes, win over a COLUMNS/LINES a shell exported
        # at its start (Textual, like Rich, would otherwise keep that width forever)
        for var in ("COLUMNS", "LINES"):
            os.environ.pop(var, None)
        app = TopApp(dash, session, node, interval)
        app.run()
        return 0
    finally:
        for d in decls:
            try:
                d.undeclare()
            except Exception as exc:
                import logging

                logging.getLogger(__name__).debug("undeclare failed: %s", exc)
        session.close()


def _app_class():
    from textual.app import App, ComposeResult
    from textual.binding import Binding
    from textual.containers import VerticalScroll
    from textual.widgets import Footer, Input, Static

    class _TopApp(App):
        """The interactive view: a body redrawn every `interval`, a filter line, key hints."""

        CSS = """
        #body { width: 100%; }
        #filter { dock: bottom; display: none; }
        #filter.open { display: block; }
        """
        BINDINGS = [
            Binding("q", "quit", "quit"),
            Binding("r", "reset", "reset faulted axes"),
            Binding("f", "filter", "filter"),
            Binding("escape", "close_filter", "close filter", show=False),
        ]
        ENABLE_COMMAND_PALETTE = False

        def __init__(self, dash: Dashboard, session, node: str, interval: float):
            super().__init__()
            self.dash, self.session, self.node_expr, self.interval = dash, session, node, interval
            self.flt = ""
            self._stop = threading.Event()

        def compose(self) -> ComposeResult:
            with VerticalScroll():
                yield Static(id="body")
            yield Input(
                placeholder="filter: node or node/axis substring; Enter applies, Esc closes", id="filter"
            )
            yield Footer()

        def on_mount(self) -> None:
            self.set_interval(self.interval, self.redraw)
            self.redraw()
            threading.Thread(target=self._poll_status, name="top-status", daemon=True).start()

        def on_unmount(self) -> None:
            self._stop.set()

        def _poll_status(self) -> None:
            from grc_hil.telemetry.zenoh import query_status

            while not self._stop.is_set():
                try:
                    self.dash.set_status(query_status(self.session, self.node_expr, timeout=1.0))
                except Exception as exc:  # a closing session
                    self.dash.message = f"status query failed: {exc}"
                self._stop.wait(1.0)

        def redraw(self) -> None:
            from rich.console import Group

            width = max(40, self.size.width - 1)
            self.query_one("#body", Static).update(Group(*self.dash.lines(width, self.flt)))

        def action_filter(self) -> None:
            box = self.query_one("#filter", Input)
            box.value = self.flt
            box.add_class("open")
            box.focus()

        def action_close_filter(self) -> None:
            box = self.query_one("#filter", Input)
            box.remove_class("open")
            self.set_focus(None)

        def on_input_submitted(self, event: Input.Submitted) -> None:
            self.flt = event.value.strip()
            self.action_close_filter()
            self.redraw()

        def action_reset(self) -> None:
            targets = self.dash.faulted(self.flt)
            if not targets:
                self.dash.message = "reset: no faulted axis shown"
                self.redraw()
                return
            self.dash.message = "reset: asking " + ", ".join(f"{n}/{a}" for n, a in targets)
            self.redraw()
            threading.Thread(target=self._reset, args=(targets,), name="top-reset", daemon=True).start()

        def _reset(self, targets: list[tuple[str, str]]) -> None:
            from grc_hil.telemetry.zenoh import request_reset

            said = []
            for n, a in targets:
                try:
                    rep = request_reset(self.session, n, a, timeout=5.0)
                except Exception as exc:
                    rep = {"accepted": False, "text": f"request failed: {exc}"}
                said.append(reset_text(n, a, rep))
            self.dash.message = "; ".join(said)
            try:
                self.call_from_thread(self.redraw)
            except RuntimeError:  # the app is closing
                pass

    return _TopApp


def TopApp(dash: Dashboard, session, node: str = "*", interval: float = 0.5):
    """The Textual app (imported only for the interactive view)."""
    return _app_class()(dash, session, node, interval)
