"""`grc-hil top` in a real terminal: tmux runs it against `grc-hil run` on `grc-hil emulate`.

The pane is read with `tmux capture-pane` (text, and with -e its colours) while the daemon
runs, faults (its emulator is stopped), refuses a reset, and is SIGKILLed; `q` ends top
with exit code 0.
"""

from __future__ import annotations

import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import time

import pytest
from rig import (
    ROOT,
    bus_of,
    free_port,
    start_daemon,
    start_emulator,
    wheel_profile,
    write_config,
)

pytestmark = pytest.mark.slow
WIDTH, HEIGHT = 110, 60

if shutil.which("tmux") is None:
    if os.environ.get("CI"):
        raise RuntimeError("tmux is missing: .ci/run installs it, the dashboard test needs it")
    pytest.skip("tmux is not installed (apt-get install tmux)", allow_module_level=True)


class Pane:
    """A detached tmux session on its own server socket, running one command."""

    def __init__(self, tmp_path, command: list[str]):
        self.sock = f"grc-hil-test-{os.getpid()}-{time.monotonic_ns()}"
        self.rc = tmp_path / "top.rc"
        env = f"PYTHONPATH={os.environ.get('PYTHONPATH', ROOT)}"
        shell = f"env {env} {' '.join(command)}; echo $? > {self.rc}"
        size = f"{WIDTH}x{HEIGHT}"  # the window has this size from its start, no resize race
        self.tmux(
            "-f", "/dev/null", "start-server", ";", "set-option", "-g", "default-size", size, ";",
            "new-session", "-d", "-s", "top", "-x", str(WIDTH), "-y", str(HEIGHT), shell,
        )  # fmt: skip

    def tmux(self, *args: str) -> str:
        r = subprocess.run(["tmux", "-L", self.sock, *args], capture_output=True, text=True, timeout=20)
        if r.returncode != 0:
            raise AssertionError(f"tmux {args[0]}: {r.stderr.strip()}")
        return r.stdout

    def text(self, *flags: str) -> str:
        return self.tmux("capture-pane", "-p", "-t", "top", *flags)

    def wait_for(self, pattern: str, timeout: float = 30.0) -> str:
        end = time.monotonic() + timeout
        screen = ""
        while time.monotonic() < end:
            screen = self.text()
            if re.search(pattern, screen):
                return screen
            time.sleep(0.3)
        raise AssertionError(f"no {pattern!r} on the screen:\n{screen}")

    def keys(self, *keys: str) -> None:
        self.tmux("send-keys", "-t", "top", *keys)

    def alive(self) -> bool:
        return (
            subprocess.run(
                ["tmux", "-L", self.sock, "has-session", "-t", "top"], capture_output=True
            ).returncode
            == 0
        )

    def close(self) -> None:
        subprocess.run(["tmux", "-L", self.sock, "kill-server"], capture_output=True)


def _style_before(ansi: str, word: str) -> str:
    """The SGR escape sequences right before the first `word` on a line of `ansi`."""
    m = re.search(r"((?:\x1b\[[0-9;]*m)+)" + re.escape(word), ansi)
    assert m, f"{word!r} without a colour of its own"
    return m.group(1)


def test_top_in_tmux_against_a_live_daemon(tmp_path, procs):
    prof = wheel_profile(tmp_path)
    port = free_port(socket.SOCK_DGRAM)
    zport = free_port()
    tel = {"zenoh": {"mode": "peer", "listen": [f"tcp/127.0.0.1:{zport}"], "connect": []}}
    cfg = write_config(tmp_path, prof, bus_of(port), telemetry=tel)
    emu = start_emulator(procs, prof, port)
    d = start_daemon(procs, cfg, tmp_path / "run.mcap")
    d.wait_for("ready")
    pane = Pane(tmp_path, [sys.executable, "-m", "grc_hil.cli", "top", "--connect", f"tcp/127.0.0.1:{zport}"])
    try:
        # live: the node, its axis running, timing, the states, commands against limits
        screen = pane.wait_for(r"axis wheel  mode RUNNING", timeout=40)
        screen = pane.wait_for(r"cmd valve +[▁▂▃▄▅▆▇█]{20,}")  # a command history has built up
        assert re.search(r"== node t RUNNING +alive", screen), screen
        # the error sparkline is of the wheel's error_state, its ground speed (x2)
        for text in ("loop  cycle", "wake", "overruns", "missed", "s_ground", "chi_hat", "e v_ground"):
            assert text in screen, (text, screen)
        assert re.search(r"cmd valve .*\[\s*-10,\s*10\]", screen), screen
        assert re.search(r"cycle µs .*[▁▂▃▄▅▆▇█]{20,}", screen), screen
        # it fits: nothing wrapped onto the next line (a wrapped tail would start at column 0)
        for x in screen.splitlines():
            assert not x or x[0] == " " or x.startswith(("grc-hil top", "== node", "t/wheel: ", "reset: ")), x
        assert any(x.endswith("…") for x in screen.splitlines()) or max(map(len, screen.splitlines())) < WIDTH
        running = _style_before(pane.text("-e"), "RUNNING")
        # a narrower terminal: the view follows, still one line per item, cut with "…"
        pane.tmux("resize-window", "-t", "top", "-x", "72", "-y", str(HEIGHT))
        time.sleep(1.5)  # a redraw or two
        narrow = pane.text()
        # the app cut the long loop line itself at the new width (tmux alone would not add "…")
        loop_line = next(x for x in narrow.splitlines() if "loop  cycle" in x)
        assert loop_line.rstrip().endswith("…") and len(loop_line.rstrip()) <= 72, narrow
        assert re.search(r"^   overruns \d+  missed \d+", narrow, re.M), narrow
        assert "== node t RUNNING" in narrow and "axis wheel  mode RUNNING" in narrow, narrow
        pane.tmux("resize-window", "-t", "top", "-x", str(WIDTH), "-y", str(HEIGHT))

        # the emulator stops answering: the axis latches FAULT, with its reason and age
        emu.kill()
        screen = pane.wait_for(r"mode FAULT .*\(latched [0-9.]+ s ago\)", timeout=30)
        line = next(x for x in screen.splitlines() if "mode FAULT" in x)
        assert re.search(r"mode FAULT  cycle \d+  \w+", line), line  # a reason follows
        assert "reason not yet known" not in pane.wait_for(r"mode FAULT .*(stale|lost)", timeout=10)
        assert re.search(r"== node t FAULT", screen), screen
        fault = _style_before(pane.text("-e"), "FAULT")
        assert fault != running and "48;" in fault, (fault, running)  # its own background
        # events are printed once: no `code: code: …`
        events = [x for x in pane.text().splitlines() if x.lstrip().startswith("event ")]
        assert events, screen
        for ev in events:
            assert not re.search(r"\b(\w+): \1:", ev), ev

        # r: the reset is asked for and the daemon's refusal shown (the drive is still silent)
        pane.keys("r")
        screen = pane.wait_for(r"t/wheel: reset refused: \S", timeout=20)

        # f: a filter that matches nothing hides the node; clearing it brings it back
        pane.keys("f")
        time.sleep(0.5)
        pane.keys("zz", "Enter")
        screen = pane.wait_for(r"filter: zz", timeout=10)
        assert "== node t" not in screen, screen
        pane.keys("f")
        time.sleep(0.5)
        pane.keys("C-u", "Enter")
        pane.wait_for(r"== node t FAULT", timeout=10)

        # the daemon is killed: its liveliness token ends and the node is marked gone
        d.p.send_signal(signal.SIGKILL)
        d.p.wait(timeout=10)
        screen = pane.wait_for(r"== node t GONE +gone: liveliness ended", timeout=30)

        # q quits, with exit code 0
        pane.keys("q")
        end = time.monotonic() + 15
        while time.monotonic() < end and not (pane.rc.exists() and pane.rc.read_text().strip()):
            time.sleep(0.2)
        assert pane.rc.read_text().strip() == "0"
        end = time.monotonic() + 10
        while time.monotonic() < end and pane.alive():
            time.sleep(0.2)
        assert not pane.alive()
    finally:
        pane.close()
