"""A minimal Foxglove WebSocket client for the tests (handshake, frames, masked text)."""

from __future__ import annotations

import base64
import os
import socket
import struct


def ws_connect(port: int, timeout: float = 10.0) -> socket.socket:
    s = socket.create_connection(("127.0.0.1", port), timeout=timeout)
    key = base64.b64encode(os.urandom(16)).decode()
    s.sendall(
        (
            f"GET / HTTP/1.1\r\nHost: 127.0.0.1:{port}\r\nUpgrade: websocket\r\nConnection: Upgrade\r\n"
            f"Sec-WebSocket-Key: {key}\r\nSec-WebSocket-Version: 13\r\n"
            f"Sec-WebSocket-Protocol: foxglove.websocket.v1, foxglove.sdk.v1\r\n\r\n"
        ).encode()
    )
    head = b""
    while b"\r\n\r\n" not in head:
        c = s.recv(1)
        assert c, "server closed during the handshake"
        head += c
    assert b" 101 " in head.split(b"\r\n")[0], head
    # foxglove-sdk >= 0.2x speaks foxglove.sdk.v1, older servers foxglove.websocket.v1
    assert b"foxglove.websocket.v1" in head or b"foxglove.sdk.v1" in head
    return s


def recv_exact(s, n: int) -> bytes:
    buf = b""
    while len(buf) < n:
        c = s.recv(n - len(buf))
        assert c, "connection closed"
        buf += c
    return buf


def ws_frames(s):
    """(opcode, payload) of each frame the server sends."""
    while True:
        b0, b1 = recv_exact(s, 2)
        n = b1 & 0x7F
        if n == 126:
            n = struct.unpack(">H", recv_exact(s, 2))[0]
        elif n == 127:
            n = struct.unpack(">Q", recv_exact(s, 8))[0]
        yield b0 & 0x0F, recv_exact(s, n)


def ws_send_text(s, text: str) -> None:
    data = text.encode()
    mask = os.urandom(4)
    n = len(data)
    head = bytes([0x81]) + (bytes([0x80 | n]) if n < 126 else bytes([0x80 | 126]) + struct.pack(">H", n))
    s.sendall(head + mask + bytes(b ^ mask[i % 4] for i, b in enumerate(data)))
