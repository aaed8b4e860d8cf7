"""A figure drawn by a child process that imports matplotlib while the caller simulates.

Importing matplotlib costs about as much CPU time as the five simulated seconds of the quick
start's `grc-hil sim pmsm_linear_eda --plot exp1.png`; with a second core, a child started
before the simulation takes that import off the command's wall time. The child gets the
finished `SimResult` through a pipe and draws it (grc_hil.analysis.plots.plot_sim). Where
`fork` is not available the figure is drawn in this process, after the simulation.
"""

from __future__ import annotations

import logging
import multiprocessing
import os
import signal

from grc_hil.errors import InputError

log = logging.getLogger(__name__)


class PlotWorker:
    """`plot_sim(res, path, control)` once, then it is done; `close()` if it never plots."""

    def __init__(self) -> None:
        self._conn = None
        self._proc = None
        if "fork" in multiprocessing.get_all_start_methods():
            ctx = multiprocessing.get_context("fork")
            self._conn, child = ctx.Pipe()
            self._proc = ctx.Process(target=_serve, args=(child,), name="grc-hil-plot", daemon=True)
            self._proc.start()
            child.close()

    def plot_sim(self, res, path: str, control, states_si=None) -> None:
        """The figure of `res` (grc_hil.analysis.plots.plot_sim) in `path`, the command axes
        labelled with `control`'s units, the states in SI with `states_si`
        (grc_hil.units.states_si(profile)); an error is one InputError naming the file."""
        if self._proc is None or self._conn is None:
            from grc_hil.analysis.plots import command_units, plot_sim

            plot_sim(res, path, command_units=command_units(control), states_si=states_si)
            return
        try:
            self._conn.send((res, path, control, states_si))
            err = self._conn.recv()
        except (EOFError, BrokenPipeError, OSError):
            err = f"the plotting process ended (exit code {self._proc.exitcode})"
        finally:
            self.close()
        if err:
            raise InputError(f"--plot {path}: {err}")

    def close(self) -> None:
        conn = self._conn
        if conn is not None:
            self._conn = None
            if self._proc is not None:
                try:  # "no figure": other children may hold the pipe too, so EOF is no signal
                    conn.send(None)
                except (BrokenPipeError, OSError):
                    pass
            conn.close()
        p = self._proc
        if p is not None:
            self._proc = None
            p.join(timeout=10)
            if p.is_alive():
                log.warning("the plotting process did not end; terminating it")
                p.terminate()
                p.join(timeout=5)


def _serve(conn) -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's to handle
    # a handler the parent installed (the daemon's SIGTERM → stop) must not keep the child
    # alive when the parent terminates it
    signal.signal(signal.SIGTERM, signal.SIG_DFL)
    parent = os.getppid()
    try:
        from grc_hil.analysis.plots import command_units, plot_sim  # the import, meanwhile

        # other children forked later hold the parent's end too, so EOF may never come:
        # also end when the parent is gone
        while not conn.poll(0.5):
            if os.getppid() != parent:
                return
        job = conn.recv()
    except (EOFError, OSError):  # closed without a figure to draw (the run failed)
        return
    if job is None:  # closed without a figure to draw
        return
    res, path, control, states_si = job
    try:
        plot_sim(res, path, command_units=command_units(control), states_si=states_si)
        conn.send(None)
    except Exception as exc:
        conn.send(f"{type(exc).__name__}: {exc}")
