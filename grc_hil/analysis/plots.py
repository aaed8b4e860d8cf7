"""PNG figures of a simulated run (matplotlib, Agg: no display needed)."""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt
import numpy as np


def plot_sim(res, path: str, title: str | None = None) -> None:
    """Reference vs measured (tracked state), its error, and every command with its limits."""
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
        ax.plot(res.t, res.u[:, i], lw=0.8)
        ax.axhline(lo, color="gray", ls=":", lw=1)
        ax.axhline(hi, color="gray", ls=":", lw=1)
        ax.set_ylabel(res.command_names[i])
    axes[-1].set_xlabel("t [s]")
    for ax in axes:
        ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def plot_compare(results: dict, path: str, title: str) -> None:
    """Several controllers on one reference: tracked state and error."""
    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    first = next(iter(results.values()))
    j = first.error_state
    name, unit = first.state_names[j], first.state_units[j]
    axes[0].plot(first.t, first.desired[:, j], "k--", lw=1.2, label="reference")
    for cname, r in results.items():
        axes[0].plot(r.t, r.x[:, j], lw=0.9, label=cname.upper())
        axes[1].plot(r.t, r.error, lw=0.8, label=cname.upper())
        span = np.array([hi - lo for lo, hi in r.command_limits])
        axes[2].plot(r.t, r.u[:, 0] / span[0], lw=0.7, label=f"{cname.upper()} {r.command_names[0]}")
    axes[0].set_ylabel(f"{name} [{unit}]")
    axes[1].set_ylabel(f"error [{unit}]")
    axes[2].set_ylabel("command / span")
    axes[2].set_xlabel("t [s]")
    axes[0].set_title(title)
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(loc="best", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
