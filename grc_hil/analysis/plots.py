"""PNG figures of a simulated run (matplotlib, Agg: no display needed)."""

from __future__ import annotations

from collections.abc import Sequence

import matplotlib

from grc_hil.units import StateSI, to_si

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def plot_sim(
    res,
    path: str,
    title: str | None = None,
    command_units: dict | None = None,
    states_si: Sequence[StateSI] | None = None,
) -> None:
    """Reference vs measured (tracked state), its error, and every command with its limits;
    `command_units` ({command: unit}, e.g. from `command_units(profile.control)`) labels
    the command axes (V for the PMSM's u_q and u_d). With `states_si`
    (`grc_hil.units.states_si(profile)`) the tracked state and its error are in SI, the
    value of the signal (x / scale + offset); without, in the profile's controller units."""
    units = command_units or {}
    j = res.error_state
    nr = res.u.shape[1]
    fig, axes = plt.subplots(2 + nr, 1, figsize=(9, 2.4 * (2 + nr)), sharex=True)
    name = res.state_names[j]
    si = states_si[j] if states_si is not None and j < len(states_si) else None
    if si is not None:
        label = f"{name}: {si.signal} [{si.si_unit}]"
        desired, measured, error = si.value(res.desired[:, j]), si.value(res.x[:, j]), si.error(res.error)
    else:
        label = f"{name} [{res.state_units[j]}]"
        desired, measured, error = res.desired[:, j], res.x[:, j], res.error
    ax = axes[0]
    ax.plot(res.t, desired, "k--", lw=1.2, label=f"{name} desired")
    ax.plot(res.t, measured, lw=1.0, label=f"{name} measured")
    ax.set_ylabel(label)
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title or f"{res.profile}: {res.controller}")
    axes[1].plot(res.t, error, lw=0.8, color="tab:red")
    axes[1].set_ylabel(f"error {label}")
    axes[1].axhline(0, color="k", lw=0.5)
    for i in range(nr):
        ax = axes[2 + i]
        lo, hi = res.command_limits[i]
        cname = res.command_names[i]
        unit, f, known = to_si(units.get(cname, ""))
        if not known:
            unit, f = units.get(cname, ""), 1.0
        lo, hi = lo * f, hi * f
        ax.plot(res.t, res.u[:, i] * f, lw=0.8, label=f"{cname} written")
        ax.axhline(lo, color="gray", ls=":", lw=1, label=f"limits [{lo:g}, {hi:g}] {unit}".rstrip())
        ax.axhline(hi, color="gray", ls=":", lw=1)
        ax.set_ylabel(f"{cname} [{unit}]" if unit else cname)
        ax.legend(loc="upper right", fontsize=8)
    axes[-1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def command_units(spec) -> dict[str, str]:
    """{command: unit} of a ControlSpec's real inputs."""
    return {spec.command_of(v): spec.controls[v].unit for v in spec.real_inputs}
