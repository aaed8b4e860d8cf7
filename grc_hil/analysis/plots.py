"""PNG figures of a simulated run (matplotlib, Agg: no display needed)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt


def plot_sim(res, path: str, title: str | None = None, command_units: dict | None = None) -> None:
    """Reference vs measured (tracked state), its error, and every command with its limits;
    `command_units` ({command: unit}, e.g. from `command_units(profile.control)`) labels
    the command axes (V for the PMSM's u_q and u_d)."""
    units = command_units or {}
    j = res.error_state
    nr = res.u.shape[1]
    fig, axes = plt.subplots(2 + nr, 1, figsize=(9, 2.4 * (2 + nr)), sharex=True)
    name, unit = res.state_names[j], res.state_units[j]
    ax = axes[0]
    ax.plot(res.t, res.desired[:, j], "k--", lw=1.2, label=f"{name} desired")
    ax.plot(res.t, res.x[:, j], lw=1.0, label=f"{name} measured")
    ax.set_ylabel(f"{name} [{unit}]")
    ax.legend(loc="best", fontsize=8)
    ax.set_title(title or f"{res.profile}: {res.controller}")
    axes[1].plot(res.t, res.error, lw=0.8, color="tab:red")
    axes[1].set_ylabel(f"error [{unit}]")
    axes[1].axhline(0, color="k", lw=0.5)
    for i in range(nr):
        ax = axes[2 + i]
        lo, hi = res.command_limits[i]
        cname = res.command_names[i]
        unit = units.get(cname, "")
        ax.plot(res.t, res.u[:, i], lw=0.8, label=f"{cname} written")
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
