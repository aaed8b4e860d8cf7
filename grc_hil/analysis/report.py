"""Report of a run from its MCAP log(s): PNG plots (matplotlib Agg) and a markdown summary.

`summary.md` starts with the run's metadata as `sim` and `run` write it into the log (the
`grc_hil` metadata record: command, node, version, seed, and per axis its profile with the
SHA-256 of the profile text, controller and bus). Times are seconds since the loop started
(the `t` of the records; events are placed on it through their wall time).

Per axis: reference vs measured per state (x vs x_d), tracking errors e, commands with their
limits, adaptive gains chi_hat (and chi_hat_I of each integral layer, by its name); for
the loop: the cycle time over the run and its histogram.
FAULT periods are shaded in every plot over time, and every axis names its unit: states
in SI, each its signal's value (x / scale + offset, the run metadata's `states_si`; the
tables keep the controller-unit figures too), commands in theirs (V, A). The error
and command statistics (RMS and max |e| per state, command range, saturated fraction) are
computed over the RUNNING cycles only, and the summary says how many those were; loop timing
covers every cycle. Events are listed in order with their time since the start.
"""

from __future__ import annotations

import json
import math
import os
import time
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from grc_hil.errors import InputError
from grc_hil.files import open_regular
from grc_hil.units import StateSI, parse_states_si, to_si

FAULT_COLOR = "tab:red"


def _open_reader(p: Path, f):
    from mcap.reader import make_reader

    if f.read(8) != b"\x89MCAP0\r\n":
        raise InputError(f"{p}: not an MCAP file (bad magic)")
    f.seek(0)
    return make_reader(f)


def _mcap_error(p: Path, exc: Exception) -> InputError:
    return InputError(
        f"{p}: cannot read MCAP ({type(exc).__name__}: {exc}); "
        f"if the run was killed, try `grc-hil recover {p}`"
    )


def read_messages(paths: Iterable[str | os.PathLike]):
    """Yield (topic, log_time_ns, message dict) from MCAP files in order (rotated segments too)."""
    for p in paths:
        p = Path(p)
        with open_regular(p, "MCAP log") as f:
            reader = _open_reader(p, f)
            try:
                for _, channel, msg in reader.iter_messages(log_time_order=False):
                    if channel.message_encoding != "json":
                        continue
                    try:
                        yield channel.topic, msg.log_time, json.loads(msg.data)
                    except ValueError:
                        continue
            except InputError:
                raise
            except Exception as exc:
                raise _mcap_error(p, exc) from None


def read_metadata(paths: Iterable[str | os.PathLike]) -> dict[str, str]:
    """The `grc_hil` metadata record of the first segment that has one ({} for none)."""
    from mcap.records import Message, Metadata
    from mcap.stream_reader import StreamReader

    for p in paths:
        p = Path(p)
        with open_regular(p, "MCAP log") as f:
            _open_reader(p, f)  # checks the magic
            f.seek(0)
            try:  # the record follows the header: a scan from the start finds it at once,
                # also in a killed run's file that has no summary section
                for rec in StreamReader(f, skip_magic=False).records:
                    if isinstance(rec, Metadata) and rec.name == "grc_hil":
                        return dict(rec.metadata)
                    if isinstance(rec, Message):
                        break
            except Exception as exc:
                raise _mcap_error(p, exc) from None
    return {}


def vector(v: Any, names) -> list:
    """A payload vector as a list: objects keyed by name (grc_hil.state/2) in `names` order,
    arrays (grc_hil.state/1 logs) as they are."""
    if isinstance(v, dict):
        return [v.get(n) for n in names] if names else list(v.values())
    return list(v or [])


def _arr(rows: list[list[Any]]) -> np.ndarray:
    if not rows:
        return np.zeros((0, 0))
    n = max(len(r) for r in rows)
    out = np.full((len(rows), n), np.nan)
    for i, r in enumerate(rows):
        out[i, : len(r)] = [np.nan if v is None else v for v in r]
    return out


def periods(t: np.ndarray, mask: np.ndarray) -> list[tuple[float, float]]:
    """Contiguous runs of `mask` over the sample times `t` as (start, end): a run ends at the
    first sample after it, or at the last sample time."""
    out: list[tuple[float, float]] = []
    if not t.size:
        return out
    m = np.asarray(mask, bool)
    edges = np.flatnonzero(np.diff(np.concatenate(([0], m.astype(np.int8), [0]))))
    for a, b in zip(edges[::2], edges[1::2]):
        out.append((float(t[a]), float(t[b]) if b < t.size else float(t[-1])))
    return out


class StateColumn:
    """One state of an axis as the report shows it: in SI (its signal's value, through the
    run metadata's `states_si`) where the log says how, else in the profile's controller
    units."""

    def __init__(self, name: str, unit: str, si: StateSI | None):
        self.name, self.controller_unit, self.si = name, unit, si

    @property
    def unit(self) -> str:
        return self.si.si_unit if self.si is not None else self.controller_unit

    @property
    def label(self) -> str:
        """`x_L: position [m]`; `x_L [cm]` where the log has no SI conversion."""
        if self.si is None:
            return f"{self.name} {_unit(self.controller_unit)}"
        return f"{self.name}: {self.si.signal} {_unit(self.si.si_unit)}"

    def value(self, x: Any) -> Any:
        """x_j (an array or a number) as shown: the signal in SI, or x_j itself."""
        return self.si.value(x) if self.si is not None else x

    def error(self, e: Any) -> Any:
        """An error of x_j as shown."""
        return self.si.error(e) if self.si is not None else e


class RunData:
    """The decoded content of a run, grouped per axis."""

    def __init__(self) -> None:
        self.state: dict[str, dict[str, list]] = defaultdict(lambda: defaultdict(list))
        self.command: dict[str, dict[str, Any]] = defaultdict(
            lambda: {"t": [], "values": defaultdict(list), "sat": defaultdict(list), "limits": {}}
        )
        self.loop: dict[str, list] = defaultdict(list)
        self.events: list[dict] = []
        self.meta: dict[str, Any] = {}
        self.run: dict[str, str] = {}  # the `grc_hil` metadata record
        self.t0_wall: float | None = None  # Unix time of the loop's t = 0

    @classmethod
    def load(cls, paths: Iterable[str | os.PathLike]) -> RunData:
        paths = list(paths)
        d = cls()
        d.run = read_metadata(paths)
        for topic, ns, m in read_messages(paths):
            parts = topic.split("/")
            if (
                d.t0_wall is None
                and isinstance(m.get("wall"), (int, float))
                and isinstance(m.get("t"), (int, float))
            ):
                d.t0_wall = float(m["wall"]) - float(m["t"])
            if topic == "/grc/loop":
                d.loop["t"].append(m.get("t", ns * 1e-9))
                for k in ("total_us", "read_us", "update_us", "write_us", "publish_us", "wake_us"):
                    d.loop[k].append(m.get(k, math.nan) if m.get(k) is not None else math.nan)
                d.loop["overruns"].append(m.get("overruns", 0) or 0)
                d.loop["missed"].append(m.get("missed", 0) or 0)
                d.loop["late"].append(m.get("late", 0) or 0)
                d.loop["drops"].append(m.get("drops") or {})
            elif topic == "/grc/events":
                d.events.append({**m, "_log_ns": ns})
            elif len(parts) == 4 and parts[3] == "state":
                s = d.state[parts[2]]
                s["t"].append(m.get("t", ns * 1e-9))
                known = d.meta.get(parts[2], {})  # a message before the axis is set up names none
                xn = m.get("state_names") or known.get("state_names") or ()
                un = m.get("u_names") or known.get("u_names") or ()
                # an integral layer's chi_hat_I is a column of chi_hat after the controls'
                ln = m.get("integral_names") or known.get("integral_names") or ()
                for k, names in (
                    ("x", xn),
                    ("x_d", xn),
                    ("e", xn),
                    ("chi_hat", [*un, *ln] if ln else un),
                    ("u", un),
                    ("u_sat", un),
                ):
                    s[k].append(vector(m.get(k), names))
                s["saturated"].append(vector(m.get("saturated"), un))
                s["mode"].append(m.get("mode"))
                if m.get("state_names"):
                    d.meta.setdefault(parts[2], {})["state_names"] = m["state_names"]
                    d.meta[parts[2]]["units"] = m.get("units", [])
                if m.get("u_names"):
                    d.meta.setdefault(parts[2], {})["u_names"] = m["u_names"]
                if m.get("integral_names"):
                    d.meta.setdefault(parts[2], {})["integral_names"] = m["integral_names"]
            elif len(parts) == 4 and parts[3] == "command":
                c = d.command[parts[2]]
                c["t"].append(m.get("t", ns * 1e-9))
                for name, v in (m.get("commands") or {}).items():
                    c["values"][name].append(math.nan if v is None else v)
                for name, v in (m.get("saturated") or {}).items():
                    c["sat"][name].append(bool(v))
                for name, lim in (m.get("limits") or {}).items():
                    c["limits"][name] = lim
        if d.t0_wall is None and d.run.get("started_unix_ns", "").isdigit():
            d.t0_wall = int(d.run["started_unix_ns"]) * 1e-9
        return d

    def axes(self) -> list[str]:
        return sorted(set(self.state) | set(self.command))

    def axis_meta(self, axis: str, key: str) -> str | None:
        """A run metadata value of an axis (`<axis>.key`, or the unprefixed one-axis form)."""
        v = self.run.get(f"{axis}.{key}")
        if v is None and len(self.axes()) == 1:
            v = self.run.get(key)
        return v

    def command_units(self, axis: str) -> dict[str, str]:
        raw = self.axis_meta(axis, "command_units")
        try:
            units = json.loads(raw) if raw else {}
        except ValueError:
            units = {}
        return {str(k): str(v) for k, v in units.items()} if isinstance(units, dict) else {}

    def states_si(self, axis: str) -> dict[str, StateSI]:
        """{state name: its way back to SI} from the run metadata ({} for an older log)."""
        return parse_states_si(self.axis_meta(axis, "states_si"))

    def state_columns(self, axis: str, n: int) -> list[StateColumn]:
        """How to show each of the `n` state columns of `axis`: in SI where the log says how."""
        meta = self.meta.get(axis, {})
        names = meta.get("state_names") or [f"x{j + 1}" for j in range(n)]
        units = meta.get("units") or []
        si = self.states_si(axis)
        out = []
        for j in range(n):
            name = names[j] if j < len(names) else f"x{j + 1}"
            conv = si.get(name)
            unit = units[j] if j < len(units) else ""
            out.append(StateColumn(name, unit or (conv.unit if conv is not None else ""), conv))
        return out

    def running(self, axis: str) -> np.ndarray:
        """Per state sample of `axis`: was the axis RUNNING."""
        return np.array([m == "RUNNING" for m in self.state.get(axis, {}).get("mode", [])], bool)

    def fault_periods(self, axis: str) -> list[tuple[float, float]]:
        s = self.state.get(axis, {})
        t = np.asarray(s.get("t", []), float)
        return periods(t, np.array([m == "FAULT" for m in s.get("mode", [])], bool))

    def running_at(self, axis: str, t: np.ndarray) -> np.ndarray:
        """RUNNING at times `t` (the mode of the latest state sample at or before each)."""
        st = np.asarray(self.state.get(axis, {}).get("t", []), float)
        run = self.running(axis)
        if not st.size:
            return np.ones(t.shape, bool)  # no states logged: nothing to exclude by
        i = np.searchsorted(st, t, side="right") - 1
        return np.where(i >= 0, run[np.clip(i, 0, st.size - 1)], False)

    def event_time(self, ev: dict) -> float | None:
        """Seconds since the start of an event (a foxglove.Log with a wall timestamp)."""
        ts = ev.get("timestamp") or {}
        wall = ts.get("sec", 0) + ts.get("nsec", 0) * 1e-9 if ts else ev.get("_log_ns", 0) * 1e-9
        if self.t0_wall is None or not wall:
            return None
        return wall - self.t0_wall


def _pct(a: np.ndarray, q: float) -> float:
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if a.size else math.nan


def summarise(d: RunData) -> dict[str, Any]:
    out: dict[str, Any] = {
        "run": dict(d.run),
        "statistics_over": "RUNNING cycles only (error and command figures); loop timing over every cycle",
        "axes": {},
        "loop": {},
        "events": [],
    }
    for axis in d.axes():
        s = d.state.get(axis, {})
        e = _arr(s.get("e", []))
        run = d.running(axis)
        cols = d.state_columns(axis, e.shape[1])
        t = np.asarray(s.get("t", []), float)
        dt = float(np.median(np.diff(t))) if t.size > 1 else 0.0
        faults = d.fault_periods(axis)
        ax: dict[str, Any] = {
            "samples": int(e.shape[0]),
            "running_samples": int(run.sum()),
            "running_s": float(run.sum() * dt),
            "fault_s": float(sum(b - a for a, b in faults)),
            "fault_periods": [{"start_s": a, "end_s": b, "duration_s": b - a} for a, b in faults],
            "profile": d.axis_meta(axis, "profile"),
            "profile_sha256": d.axis_meta(axis, "profile_sha256"),
            "controller": d.axis_meta(axis, "controller"),
            "bus": d.axis_meta(axis, "bus"),
            "states": {},
            "commands": {},
        }
        er = e[run] if run.size == e.shape[0] else e[:0]
        for j, sc in enumerate(cols):
            col = er[:, j]
            col = col[np.isfinite(col)]
            rms = float(np.sqrt(np.mean(col**2))) if col.size else math.nan
            peak = float(np.max(np.abs(col))) if col.size else math.nan
            st: dict[str, Any] = {
                # in SI where the log says how (sc.si), else in controller units
                "unit": sc.unit,
                "si": sc.si is not None and sc.si.known,
                "signal": sc.si.signal if sc.si is not None else None,
                "rms_error": float(sc.error(rms)) if math.isfinite(rms) else rms,
                "max_abs_error": float(abs(sc.error(peak))) if math.isfinite(peak) else peak,
                # the unit GRC's gains act in, as `sim --json` reports the error
                "controller_unit": sc.controller_unit,
                "rms_error_controller_units": rms,
                "max_abs_error_controller_units": peak,
            }
            if sc.si is not None and sc.si.converted:
                st["converted"] = sc.si.converted
            ax["states"][sc.name] = st
        chi = _arr(s.get("chi_hat", []))
        rows = np.flatnonzero(np.isfinite(chi).any(axis=1)) if chi.size else np.zeros(0, int)
        if len(rows):  # the last cycle that had them (not the safe STOPPING ones)
            ax["chi_hat_final"] = [None if not math.isfinite(v) else float(v) for v in chi[rows[-1]]]
            ax["chi_hat_names"] = chi_names(d.meta.get(axis, {}), chi.shape[1])
        c = d.command.get(axis)
        if c:
            cu = d.command_units(axis)
            ct = np.asarray(c["t"], float)
            crun = d.running_at(axis, ct)
            for name, vals in c["values"].items():
                unit, f = _command_si(cu.get(name, ""))
                v = np.asarray(vals, dtype=float) * f
                keep = crun[: v.size] if crun.size >= v.size else np.ones(v.size, bool)
                vr = v[keep]
                sat = np.asarray(c["sat"].get(name, []), bool)
                sr = sat[keep[: sat.size]] if sat.size == v.size else sat
                lim = c["limits"].get(name)
                ax["commands"][name] = {
                    "unit": unit,
                    "min": float(np.nanmin(vr)) if vr.size and np.isfinite(vr).any() else math.nan,
                    "max": float(np.nanmax(vr)) if vr.size and np.isfinite(vr).any() else math.nan,
                    "limits": [float(lim[0]) * f, float(lim[1]) * f] if lim and len(lim) == 2 else None,
                    "saturated_fraction": float(sr.mean()) if sr.size else 0.0,
                }
        out["axes"][axis] = ax
    if d.loop.get("total_us"):
        tot = np.asarray(d.loop["total_us"], dtype=float)
        out["loop"] = {
            "cycles": int(tot.size),
            "total_us_p50": _pct(tot, 50),
            "total_us_p99": _pct(tot, 99),
            "total_us_max": float(np.nanmax(tot)) if np.isfinite(tot).any() else math.nan,
            "wake_us_p50": _pct(np.asarray(d.loop["wake_us"], float), 50),
            "wake_us_p99": _pct(np.asarray(d.loop["wake_us"], float), 99),
            "overruns": int(max(d.loop["overruns"] or [0])),
            "missed": int(max(d.loop["missed"] or [0])),
            "late": int(max(d.loop["late"] or [0])),
            "drops": d.loop["drops"][-1] if d.loop["drops"] else {},
        }
    levels = {1: "debug", 2: "info", 3: "warning", 4: "error", 5: "fatal"}
    for ev in d.events:
        ts = ev.get("timestamp") or {}
        lvl = ev.get("level")
        out["events"].append(
            {
                "t_s": d.event_time(ev),
                "time": ts.get("sec", 0) + ts.get("nsec", 0) * 1e-9,
                "level": levels.get(lvl, "unknown") if isinstance(lvl, int) else "unknown",
                "name": ev.get("name", ""),
                "code": ev.get("file", ""),
                "message": ev.get("message", ""),
            }
        )
    out["events"].sort(key=lambda e: (e["t_s"] is None, e["t_s"] or 0.0))  # order of time
    out["start_unix_s"] = d.t0_wall
    return out


def chi_names(meta: dict, n: int) -> list[str]:
    """The names of an axis' `n` χ̂ columns, its keys in the state channel: the controls'
    (u0, u1, ..; `u_names`), then each integral layer's (ui4; `integral_names`)."""
    layers = list(meta.get("integral_names") or ())
    first = n - len(layers)  # the integral layers' columns follow the controls'
    names = [*(meta.get("u_names") or ())][:first]
    return names + [f"u{j}" for j in range(len(names), first)] + layers


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.4g}"
    return str(v)


def _unit(u: str | None) -> str:
    return f"[{u}]" if u else "[unit not logged]"


def _command_si(unit: str) -> tuple[str, float]:
    """A command's unit in SI and the factor to it (V and A are SI; a mA valve is not)."""
    si, f, known = to_si(unit)
    return (si, f) if known else (unit, 1.0)


def shade_faults(ax, spans: list[tuple[float, float]], label: bool = True) -> None:
    """Shade FAULT periods on a time axis (one legend entry)."""
    for i, (a, b) in enumerate(spans):
        ax.axvspan(
            a,
            b if b > a else a + 1e-9,
            color=FAULT_COLOR,
            alpha=0.15,
            lw=0,
            label="FAULT" if label and i == 0 else None,
        )


def plot(d: RunData, out: Path) -> list[Path]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    files: list[Path] = []

    def save(fig, name: str) -> None:
        p = out / name
        fig.tight_layout()
        fig.savefig(p, dpi=100)
        plt.close(fig)
        files.append(p)

    all_faults: list[tuple[float, float]] = []
    for axis in d.axes():
        s = d.state.get(axis)
        faults = d.fault_periods(axis)
        all_faults += faults
        if s and s["t"]:
            t = np.asarray(s["t"], float)
            x, xd, e = _arr(s["x"]), _arr(s["x_d"]), _arr(s["e"])
            n = max(x.shape[1], 1)
            cols = d.state_columns(axis, max(n, e.shape[1]))
            fig, axs = plt.subplots(n, 1, figsize=(9, 2.2 * n), sharex=True, squeeze=False)
            for j in range(n):
                a = axs[j, 0]
                if xd.shape[1] > j:
                    a.plot(t, cols[j].value(xd[:, j]), "--", label="reference x_d", lw=1)
                if x.shape[1] > j:
                    a.plot(t, cols[j].value(x[:, j]), label="measured x", lw=1)
                shade_faults(a, faults)
                a.set_ylabel(cols[j].label)
                a.legend(loc="upper right", fontsize=7)
            axs[-1, 0].set_xlabel("t [s]")
            fig.suptitle(f"{axis}: reference vs measured")
            save(fig, f"{axis}_states.png")
            fig, axs = plt.subplots(
                e.shape[1] or 1, 1, figsize=(9, 2.0 * max(e.shape[1], 1)), sharex=True, squeeze=False
            )
            for j in range(e.shape[1]):
                axs[j, 0].plot(t, cols[j].error(e[:, j]), lw=1)
                shade_faults(axs[j, 0], faults)
                axs[j, 0].set_ylabel(f"e {cols[j].label}")
                if faults and j == 0:
                    axs[j, 0].legend(loc="upper right", fontsize=7)
            axs[-1, 0].set_xlabel("t [s]")
            fig.suptitle(f"{axis}: tracking errors e = x - x_d")
            save(fig, f"{axis}_errors.png")
            chi = _arr(s["chi_hat"])
            if chi.size:
                fig, a = plt.subplots(figsize=(9, 3))
                for j, name in enumerate(chi_names(d.meta.get(axis, {}), chi.shape[1])):
                    a.plot(t, chi[:, j], label=f"chi_hat_{name}", lw=1)
                shade_faults(a, faults)
                a.set_xlabel("t [s]")
                a.set_ylabel("χ̂ [1] (dimensionless)")
                a.legend(fontsize=7)
                a.set_title(f"{axis}: adaptive gains chi_hat (eq. 22)")
                save(fig, f"{axis}_chi_hat.png")
        c = d.command.get(axis)
        if c and c["values"]:
            names = list(c["values"])
            cu = d.command_units(axis)
            fig, axs = plt.subplots(len(names), 1, figsize=(9, 2.4 * len(names)), sharex=True, squeeze=False)
            t = np.asarray(c["t"], float)
            for j, name in enumerate(names):
                a = axs[j, 0]
                unit, f = _command_si(cu.get(name, ""))
                v = np.asarray(c["values"][name], float) * f
                a.plot(t[: v.size], v, lw=1, label=name)
                lim = c["limits"].get(name)
                if lim and len(lim) == 2:
                    lim = [float(lim[0]) * f, float(lim[1]) * f]
                    a.axhline(
                        lim[0],
                        color="r",
                        ls=":",
                        lw=1,
                        label=f"limits [{_fmt(lim[0])}, {_fmt(lim[1])}] {unit or ''}",
                    )
                    a.axhline(lim[1], color="r", ls=":", lw=1)
                sat = np.asarray(c["sat"].get(name, []), bool)
                if sat.size == v.size and sat.any():
                    a.plot(t[: v.size][sat], v[sat], "r.", ms=2, label="saturated")
                shade_faults(a, faults)
                a.set_ylabel(f"{name} {_unit(unit)}")
                a.legend(loc="upper right", fontsize=7)
            axs[-1, 0].set_xlabel("t [s]")
            fig.suptitle(f"{axis}: commands and limits")
            save(fig, f"{axis}_commands.png")
    if d.loop.get("total_us"):
        lt = np.asarray(d.loop["t"], float)
        tot_all = np.asarray(d.loop["total_us"], float)
        tot = tot_all[np.isfinite(tot_all)]
        fig, (a0, a1) = plt.subplots(2, 1, figsize=(9, 6))
        a0.plot(lt, tot_all, lw=0.6)
        shade_faults(a0, sorted(all_faults))
        a0.set_xlabel("t [s]")
        a0.set_ylabel("cycle time [µs]")
        if (tot > 0).any():
            a0.set_yscale("log")
        if all_faults:
            a0.legend(loc="upper right", fontsize=7)
        a0.set_title("loop timing (FAULT of any axis shaded)")
        a1.hist(tot, bins=100, log=True)
        a1.set_xlabel("cycle time read+update+write+publish [µs]")
        a1.set_ylabel("cycles [count]")
        save(fig, "loop_timing.png")
    return files


def _si_note(states: dict[str, dict]) -> str:
    """What the state units of an axis' table and plots are."""
    if not any(st["signal"] is not None for st in states.values()):
        return (
            "States in the profile's controller units: this log carries no SI conversion "
            "(`states_si`, written by an older grc-hil)."
        )
    out = (
        "States in SI: each is the value of its signal (signal = x / scale + offset, the "
        "profile's `states:`), in the signal's unit made SI; the last columns are the "
        "controller units GRC's gains act in (as `sim --json` reports the error)."
    )
    conv = [f"{n}: {st['converted']}" for n, st in states.items() if st.get("converted")]
    if conv:
        out += " Converted to SI: " + "; ".join(conv) + "."
    # the controller unit names another quantity (the wheel: cm at the ground, rad at the motor)
    other = [
        f"{n} ({st['controller_unit']}) from {st['signal']} in {st['unit']}"
        for n, st in states.items()
        if st["signal"] is not None
        and to_si(st["controller_unit"])[2]
        and to_si(st["controller_unit"])[0] != st["unit"]
    ]
    if other:
        out += (
            " Shown as the signal it is measured by, whose quantity differs from the state's "
            "controller unit (a gear or a wheel between them): " + "; ".join(other) + "."
        )
    unknown = [f"{n} ({st['unit']})" for n, st in states.items() if st["signal"] is not None and not st["si"]]
    if unknown:
        out += " Not SI, unit unknown to grc-hil, shown as reported: " + ", ".join(unknown) + "."
    return out


def _iso(t: float | None) -> str:
    if t is None:
        return "-"
    return time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime(t))


def _run_section(d: RunData, summ: dict) -> list[str]:
    r = d.run
    rows = [
        ("command", r.get("command")),
        ("node", r.get("node")),
        ("grc-hil version", r.get("version")),
        ("seed", r.get("seed")),
        ("config", r.get("config")),
        ("started", _iso(summ.get("start_unix_s"))),
    ]
    lines = ["## Run", "", "| | |", "|---|---|"]
    lines += [f"| {k} | {v if v not in (None, '') else '-'} |" for k, v in rows]
    lines += [
        "",
        "| axis | profile | profile SHA-256 | controller | bus |",
        "|---|---|---|---|---|",
    ]
    for axis, ax in summ["axes"].items():
        lines.append(
            f"| {axis} | {ax['profile'] or '-'} | `{ax['profile_sha256'] or '-'}` | "
            f"{ax['controller'] or '-'} | `{ax['bus'] or '-'}` |"
        )
    if not r:
        lines += ["", "This log carries no run metadata (written by an older grc-hil)."]
    return lines + [""]


def write_report(paths: list[str | os.PathLike], out: str | os.PathLike) -> dict[str, Any]:
    """Plots and `summary.md` in `out`; returns the summary dict (plus the file list)."""
    out = Path(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise InputError(f"{out}: cannot create the output directory ({exc.strerror})") from None
    d = RunData.load(paths)
    if not d.axes() and not d.loop and not d.events:
        raise InputError(f"{', '.join(map(str, paths))}: no grc-hil channels (/grc/...) in the log")
    summ = summarise(d)
    files = plot(d, out)
    lines = [f"# Run report: {', '.join(Path(p).name for p in paths)}", ""]
    lines += _run_section(d, summ)
    lines += [
        "Times are seconds since the loop started. Error and command statistics are computed "
        "over RUNNING cycles only (not INIT, READY, FAULT or STOPPING); loop timing covers every "
        "cycle. FAULT periods are shaded red in every plot over time.",
        "",
    ]
    for axis, ax in summ["axes"].items():
        lines += [
            f"## Axis `{axis}`",
            "",
            f"{ax['samples']} samples, {ax['running_samples']} RUNNING ({ax['running_s']:.3f} s); "
            f"FAULT {ax['fault_s']:.3f} s in {len(ax['fault_periods'])} period(s).",
            "",
            "| state | signal | unit | RMS error (RUNNING) | max abs error (RUNNING) | "
            "controller unit | RMS error (RUNNING, controller unit) |",
            "|---|---|---|---|---|---|---|",
        ]
        for name, st in ax["states"].items():
            lines.append(
                f"| {name} | {st['signal'] or '-'} | {st['unit'] or '-'} | {_fmt(st['rms_error'])} | "
                f"{_fmt(st['max_abs_error'])} | {st['controller_unit'] or '-'} | "
                f"{_fmt(st['rms_error_controller_units'])} |"
            )
        lines += ["", _si_note(ax["states"])]
        if ax["commands"]:
            lines += [
                "",
                "| command | unit | min (RUNNING) | max (RUNNING) | limits | saturated (RUNNING) |",
                "|---|---|---|---|---|---|",
            ]
            for name, c in ax["commands"].items():
                lim = c["limits"]
                lims = f"[{_fmt(lim[0])}, {_fmt(lim[1])}]" if lim else "-"
                lines.append(
                    f"| {name} | {c['unit'] or '-'} | {_fmt(c['min'])} | {_fmt(c['max'])} | {lims} | "
                    f"{100 * c['saturated_fraction']:.2f} % |"
                )
        if ax["fault_periods"]:
            lines += ["", "| FAULT from [s] | to [s] | duration [s] |", "|---|---|---|"]
            for fp in ax["fault_periods"]:
                lines.append(f"| {fp['start_s']:.3f} | {fp['end_s']:.3f} | {fp['duration_s']:.3f} |")
        if "chi_hat_final" in ax:
            named = zip(ax["chi_hat_names"], ax["chi_hat_final"])
            lines += ["", "Final chi_hat: " + ", ".join(f"{n} {_fmt(v)}" for n, v in named)]
        lines.append("")
        for f in files:
            if f.name.startswith(f"{axis}_"):
                lines.append(f"![{f.stem}]({f.name})")
        lines.append("")
    lp = summ["loop"]
    if lp:
        lines += [
            "## Loop timing (every cycle)",
            "",
            "| cycles | p50 µs | p99 µs | max µs | wake p99 µs | overruns | missed | late |",
            "|---|---|---|---|---|---|---|---|",
            f"| {lp['cycles']} | {_fmt(lp['total_us_p50'])} | {_fmt(lp['total_us_p99'])} | "
            f"{_fmt(lp['total_us_max'])} | {_fmt(lp['wake_us_p99'])} | {lp['overruns']} | {lp['missed']} "
            f"| {lp['late']} |",
            "",
            f"Hand-off drops: {json.dumps(lp['drops'])}",
            "",
            "![loop timing](loop_timing.png)",
            "",
        ]
    lines += ["## Events", ""]
    if summ["events"]:
        lines += ["| t [s] | level | source | code | message |", "|---|---|---|---|---|"]
        for ev in summ["events"]:
            when = f"{ev['t_s']:.3f}" if ev["t_s"] is not None else "-"
            lines.append(
                f"| {when} | {ev['level']} | {ev['name']} | {ev['code']} | {ev['message'].replace('|', '/')} |"
            )
    else:
        lines.append("No events.")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    summ["files"] = [str(f) for f in files] + [str(out / "summary.md")]
    return summ
