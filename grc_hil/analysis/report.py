"""Report of a run from its MCAP log(s): PNG plots (matplotlib Agg) and a markdown summary.

Per axis: reference vs measured per state (x vs x_d), tracking errors e, commands with their
limits, adaptive gains chi_hat; for the loop: a histogram of the cycle time. The summary holds
RMS and max |e| per state, the saturated fraction per command, loop timing p50/p99/max,
overruns and missed cycles, and the events (faults, warnings) in order.
"""

from __future__ import annotations

import json
import math
import os
from collections import defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

from grc_hil.errors import InputError
from grc_hil.files import open_regular


def read_messages(paths: Iterable[str | os.PathLike]):
    """Yield (topic, log_time_ns, message dict) from MCAP files in order (rotated segments too)."""
    from mcap.reader import make_reader

    for p in paths:
        p = Path(p)
        with open_regular(p, "MCAP log") as f:
            if f.read(8) != b"\x89MCAP0\r\n":
                raise InputError(f"{p}: not an MCAP file (bad magic)")
            f.seek(0)
            try:
                reader = make_reader(f)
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
                raise InputError(
                    f"{p}: cannot read MCAP ({type(exc).__name__}: {exc}); "
                    f"if the run was killed, try `grc-hil recover {p}`"
                ) from None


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

    @classmethod
    def load(cls, paths: Iterable[str | os.PathLike]) -> RunData:
        d = cls()
        for topic, ns, m in read_messages(paths):
            parts = topic.split("/")
            if topic == "/grc/loop":
                d.loop["t"].append(m.get("t", ns * 1e-9))
                for k in ("total_us", "read_us", "update_us", "write_us", "publish_us", "wake_us"):
                    d.loop[k].append(m.get(k, math.nan) if m.get(k) is not None else math.nan)
                d.loop["overruns"].append(m.get("overruns", 0) or 0)
                d.loop["missed"].append(m.get("missed", 0) or 0)
                d.loop["late"].append(m.get("late", 0) or 0)
                d.loop["drops"].append(m.get("drops") or {})
            elif topic == "/grc/events":
                d.events.append(m)
            elif len(parts) == 4 and parts[3] == "state":
                s = d.state[parts[2]]
                s["t"].append(m.get("t", ns * 1e-9))
                xn, un = m.get("state_names") or (), m.get("u_names") or ()
                for k, names in (
                    ("x", xn),
                    ("x_d", xn),
                    ("e", xn),
                    ("chi_hat", un),
                    ("u", un),
                    ("u_sat", un),
                ):
                    s[k].append(vector(m.get(k), names))
                s["saturated"].append(vector(m.get("saturated"), un))
                s["mode"].append(m.get("mode"))
                if "state_names" in m:
                    d.meta.setdefault(parts[2], {})["state_names"] = m["state_names"]
                    d.meta[parts[2]]["units"] = m.get("units", [])
                if "u_names" in m:
                    d.meta.setdefault(parts[2], {})["u_names"] = m["u_names"]
            elif len(parts) == 4 and parts[3] == "command":
                c = d.command[parts[2]]
                c["t"].append(m.get("t", ns * 1e-9))
                for name, v in (m.get("commands") or {}).items():
                    c["values"][name].append(math.nan if v is None else v)
                for name, v in (m.get("saturated") or {}).items():
                    c["sat"][name].append(bool(v))
                for name, lim in (m.get("limits") or {}).items():
                    c["limits"][name] = lim
        return d

    def axes(self) -> list[str]:
        return sorted(set(self.state) | set(self.command))


def _pct(a: np.ndarray, q: float) -> float:
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if a.size else math.nan


def summarise(d: RunData) -> dict[str, Any]:
    out: dict[str, Any] = {"axes": {}, "loop": {}, "events": []}
    for axis in d.axes():
        s = d.state.get(axis, {})
        e = _arr(s.get("e", []))
        names = d.meta.get(axis, {}).get("state_names") or [f"x{j + 1}" for j in range(e.shape[1])]
        units = d.meta.get(axis, {}).get("units") or [""] * len(names)
        ax: dict[str, Any] = {"samples": int(e.shape[0]), "states": {}, "commands": {}}
        for j in range(e.shape[1]):
            col = e[:, j]
            col = col[np.isfinite(col)]
            name = names[j] if j < len(names) else f"x{j + 1}"
            ax["states"][name] = {
                "unit": units[j] if j < len(units) else "",
                "rms_error": float(np.sqrt(np.mean(col**2))) if col.size else math.nan,
                "max_abs_error": float(np.max(np.abs(col))) if col.size else math.nan,
            }
        chi = _arr(s.get("chi_hat", []))
        if chi.size:
            ax["chi_hat_final"] = [None if not math.isfinite(v) else float(v) for v in chi[-1]]
        c = d.command.get(axis)
        if c:
            for name, vals in c["values"].items():
                v = np.asarray(vals, dtype=float)
                sat = c["sat"].get(name, [])
                ax["commands"][name] = {
                    "min": float(np.nanmin(v)) if v.size else math.nan,
                    "max": float(np.nanmax(v)) if v.size else math.nan,
                    "limits": c["limits"].get(name),
                    "saturated_fraction": (sum(sat) / len(sat)) if sat else 0.0,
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
        out["events"].append(
            {
                "time": ts.get("sec", 0) + ts.get("nsec", 0) * 1e-9,
                "level": levels.get(ev.get("level"), "unknown"),
                "name": ev.get("name", ""),
                "code": ev.get("file", ""),
                "message": ev.get("message", ""),
            }
        )
    return out


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, float):
        return "nan" if not math.isfinite(v) else f"{v:.4g}"
    return str(v)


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

    for axis in d.axes():
        s = d.state.get(axis)
        meta = d.meta.get(axis, {})
        if s and s["t"]:
            t = np.asarray(s["t"], float)
            x, xd, e = _arr(s["x"]), _arr(s["x_d"]), _arr(s["e"])
            n = max(x.shape[1], 1)
            names = meta.get("state_names") or [f"x{j + 1}" for j in range(n)]
            units = meta.get("units") or [""] * n
            lab = [
                f"{names[j] if j < len(names) else f'x{j + 1}'} [{units[j] if j < len(units) else ''}]"
                for j in range(n)
            ]
            fig, axs = plt.subplots(n, 1, figsize=(9, 2.2 * n), sharex=True, squeeze=False)
            for j in range(n):
                a = axs[j, 0]
                if xd.shape[1] > j:
                    a.plot(t, xd[:, j], "--", label="reference x_d", lw=1)
                a.plot(t, x[:, j], label="measured x", lw=1)
                a.set_ylabel(lab[j])
                a.legend(loc="upper right", fontsize=7)
            axs[-1, 0].set_xlabel("t [s]")
            fig.suptitle(f"{axis}: reference vs measured")
            save(fig, f"{axis}_states.png")
            fig, axs = plt.subplots(
                e.shape[1] or 1, 1, figsize=(9, 2.0 * max(e.shape[1], 1)), sharex=True, squeeze=False
            )
            for j in range(e.shape[1]):
                axs[j, 0].plot(t, e[:, j], lw=1)
                axs[j, 0].set_ylabel(f"e {lab[j] if j < len(lab) else j}")
            axs[-1, 0].set_xlabel("t [s]")
            fig.suptitle(f"{axis}: tracking errors e = x - x_d")
            save(fig, f"{axis}_errors.png")
            chi = _arr(s["chi_hat"])
            if chi.size:
                fig, a = plt.subplots(figsize=(9, 3))
                for j in range(chi.shape[1]):
                    a.plot(t, chi[:, j], label=f"chi_hat_{j}", lw=1)
                a.set_xlabel("t [s]")
                a.legend(fontsize=7)
                a.set_title(f"{axis}: adaptive gains chi_hat (eq. 22)")
                save(fig, f"{axis}_chi_hat.png")
        c = d.command.get(axis)
        if c and c["values"]:
            names = list(c["values"])
            fig, axs = plt.subplots(len(names), 1, figsize=(9, 2.4 * len(names)), sharex=True, squeeze=False)
            t = np.asarray(c["t"], float)
            for j, name in enumerate(names):
                a = axs[j, 0]
                v = np.asarray(c["values"][name], float)
                a.plot(t[: v.size], v, lw=1, label=name)
                lim = c["limits"].get(name)
                if lim and len(lim) == 2:
                    a.axhline(lim[0], color="r", ls=":", lw=1, label="limits")
                    a.axhline(lim[1], color="r", ls=":", lw=1)
                sat = np.asarray(c["sat"].get(name, []), bool)
                if sat.size == v.size and sat.any():
                    a.plot(t[: v.size][sat], v[sat], "r.", ms=2, label="saturated")
                a.set_ylabel(name)
                a.legend(loc="upper right", fontsize=7)
            axs[-1, 0].set_xlabel("t [s]")
            fig.suptitle(f"{axis}: commands and limits")
            save(fig, f"{axis}_commands.png")
    if d.loop.get("total_us"):
        tot = np.asarray(d.loop["total_us"], float)
        tot = tot[np.isfinite(tot)]
        fig, a = plt.subplots(figsize=(8, 3.5))
        a.hist(tot, bins=100, log=True)
        a.set_xlabel("cycle time read+update+write+publish [µs]")
        a.set_ylabel("cycles")
        a.set_title("loop timing")
        save(fig, "loop_timing.png")
    return files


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
    for axis, ax in summ["axes"].items():
        lines += [
            f"## Axis `{axis}` ({ax['samples']} samples)",
            "",
            "| state | unit | RMS error | max abs error |",
            "|---|---|---|---|",
        ]
        for name, st in ax["states"].items():
            lines.append(f"| {name} | {st['unit']} | {_fmt(st['rms_error'])} | {_fmt(st['max_abs_error'])} |")
        if ax["commands"]:
            lines += ["", "| command | min | max | limits | saturated |", "|---|---|---|---|---|"]
            for name, c in ax["commands"].items():
                lim = c["limits"]
                lims = f"[{_fmt(float(lim[0]))}, {_fmt(float(lim[1]))}]" if lim else "-"
                lines.append(
                    f"| {name} | {_fmt(c['min'])} | {_fmt(c['max'])} | {lims} | "
                    f"{100 * c['saturated_fraction']:.2f} % |"
                )
        if "chi_hat_final" in ax:
            lines += ["", "Final chi_hat: " + ", ".join(_fmt(v) for v in ax["chi_hat_final"])]
        lines.append("")
        for f in files:
            if f.name.startswith(f"{axis}_"):
                lines.append(f"![{f.stem}]({f.name})")
        lines.append("")
    lp = summ["loop"]
    if lp:
        lines += [
            "## Loop timing",
            "",
            "| cycles | p50 µs | p99 µs | max µs | wake p99 µs | overruns | missed |",
            "|---|---|---|---|---|---|---|",
            f"| {lp['cycles']} | {_fmt(lp['total_us_p50'])} | {_fmt(lp['total_us_p99'])} | "
            f"{_fmt(lp['total_us_max'])} | {_fmt(lp['wake_us_p99'])} | {lp['overruns']} | {lp['missed']} |",
            "",
            f"Hand-off drops: {json.dumps(lp['drops'])}",
            "",
            "![loop timing](loop_timing.png)",
            "",
        ]
    lines += ["## Events", ""]
    if summ["events"]:
        lines += ["| time | level | source | code | message |", "|---|---|---|---|---|"]
        for ev in summ["events"]:
            lines.append(
                f"| {ev['time']:.3f} | {ev['level']} | {ev['name']} | {ev['code']} | "
                f"{ev['message'].replace('|', '/')} |"
            )
    else:
        lines.append("No events.")
    (out / "summary.md").write_text("\n".join(lines) + "\n")
    summ["files"] = [str(f) for f in files] + [str(out / "summary.md")]
    return summ
