"""Test helpers around tools/veth-rig: a veth pair per test, removed afterwards."""

import contextlib
import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RIG = os.path.join(ROOT, "tools", "veth-rig")


def unavailable() -> str | None:
    r = subprocess.run([sys.executable, RIG, "check"], capture_output=True, text=True)
    return r.stderr.strip() or f"veth-rig check exited {r.returncode}" if r.returncode else None


_WHY = unavailable()
#: the tests that need a veth pair say why they cannot run here
needs_veth = pytest.mark.skipif(_WHY is not None, reason=f"no veth pair here: {_WHY}")


@contextlib.contextmanager
def veth_pair(netns: bool = False):
    """(master end, slave end, namespace or None); the slave end is in the namespace."""
    out = subprocess.run(
        [sys.executable, RIG, "up", *(["--netns"] if netns else [])],
        capture_output=True,
        text=True,
        check=True,
    ).stdout.split()
    master, slave, ns = out[0], out[1], (out[2] if len(out) > 2 else None)
    try:
        yield master, slave, ns
    finally:
        subprocess.run(
            [sys.executable, RIG, "down", master, *(["--netns", ns] if ns else [])],
            capture_output=True,
            text=True,
        )


def in_netns(ns, cmd):
    return ["ip", "netns", "exec", ns, *cmd] if ns else cmd
