"""A Zenoh router in a Python process (zenohd is not on PyPI): `python tools/zenoh/router.py CONFIG [--seconds N]`.

Prints `ready` once the session is open; stops after --seconds (default: run until killed).
"""

import argparse
import sys
import time

import zenoh


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("config", help="JSON5 file or JSON5 text with mode: router")
    ap.add_argument("--seconds", type=float, default=None)
    a = ap.parse_args()
    text = a.config
    cfg = zenoh.Config.from_json5(text) if text.lstrip().startswith("{") else zenoh.Config.from_file(text)
    with zenoh.open(cfg):
        print("ready", flush=True)
        end = None if a.seconds is None else time.monotonic() + a.seconds
        while end is None or time.monotonic() < end:
            time.sleep(0.1)
    return 0


if __name__ == "__main__":
    sys.exit(main())
