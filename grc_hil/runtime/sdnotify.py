"""sd_notify(3) written against the protocol, without python-systemd.

The service manager passes `$NOTIFY_SOCKET`: a file-system path of an AF_UNIX datagram socket,
or, when it starts with '@', a name in the abstract namespace. A notification is one datagram
of newline-separated `KEY=VALUE` assignments (READY=1, STOPPING=1, WATCHDOG=1, STATUS=...).
`$WATCHDOG_USEC` (and `$WATCHDOG_PID`, when set, naming this process) enables the watchdog:
the service must send WATCHDOG=1 more often than that; systemd's documentation recommends
every half interval.

Sending never blocks and never raises: the socket is non-blocking and failures are counted
(`errors`), so a busy or absent service manager cannot stall the loop. Without
`$NOTIFY_SOCKET` every call is a no-op that returns False.
"""

from __future__ import annotations

import os
import socket


class Notifier:
    def __init__(self, environ: dict | None = None):
        env = os.environ if environ is None else environ
        self.address: str | None = env.get("NOTIFY_SOCKET") or None
        self.errors = 0
        self.sent = 0
        self.last_error: str | None = None
        self._sock: socket.socket | None = None
        self._addr: str | None = None
        if self.address:
            if self.address.startswith("@"):
                self._addr = "\0" + self.address[1:]
            elif self.address.startswith("/"):
                self._addr = self.address
            else:
                # vsock: and other transports are not supported; report, do not fail
                self.last_error = f"unsupported NOTIFY_SOCKET address {self.address!r}"
                self.address = None
        if self._addr is not None:
            self._sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM | socket.SOCK_CLOEXEC)
            self._sock.setblocking(False)
        self._watchdog_usec = None
        usec = env.get("WATCHDOG_USEC")
        pid = env.get("WATCHDOG_PID")
        if usec and (not pid or pid == str(os.getpid())):
            try:
                v = int(usec)
                if v > 0:
                    self._watchdog_usec = v
            except ValueError:
                self.last_error = f"bad WATCHDOG_USEC {usec!r}"

    @property
    def enabled(self) -> bool:
        return self._sock is not None

    def watchdog_interval(self) -> float | None:
        """The watchdog timeout in seconds, or None when systemd did not ask for pings."""
        return None if self._watchdog_usec is None else self._watchdog_usec / 1e6

    def notify(self, *assignments: str) -> bool:
        """Send one datagram with the given `KEY=VALUE` lines. True when it was sent."""
        if self._sock is None or self._addr is None:
            return False
        msg = "\n".join(assignments).encode("utf-8", "replace")
        try:
            self._sock.sendto(msg, self._addr)
        except OSError as exc:
            self.errors += 1
            self.last_error = f"{type(exc).__name__}: {exc}"
            return False
        self.sent += 1
        return True

    @staticmethod
    def _status(text: str) -> str:
        # STATUS= is one line; newlines would start new assignments
        return "STATUS=" + " ".join(str(text).split("\n"))

    def ready(self, status: str | None = None) -> bool:
        lines = ["READY=1", f"MAINPID={os.getpid()}"]
        if status:
            lines.append(self._status(status))
        return self.notify(*lines)

    def stopping(self, status: str | None = None) -> bool:
        lines = ["STOPPING=1"]
        if status:
            lines.append(self._status(status))
        return self.notify(*lines)

    def watchdog(self) -> bool:
        return self.notify("WATCHDOG=1")

    def status(self, text: str) -> bool:
        return self.notify(self._status(text))

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None
