"""Log lines carry sd-daemon priority prefixes under the journal, plain text elsewhere."""

from __future__ import annotations

import io
import logging
import subprocess
import sys

import pytest

from grc_hil.runtime import logsetup


@pytest.fixture
def restore_root():
    root = logging.getLogger()
    handlers, level = list(root.handlers), root.level
    yield
    for h in list(root.handlers):
        root.removeHandler(h)
    for h in handlers:
        root.addHandler(h)
    root.setLevel(level)


@pytest.mark.parametrize(
    "level,prefix",
    [
        (logging.CRITICAL, "<2>"),
        (logging.ERROR, "<3>"),
        (logging.WARNING, "<4>"),
        (logging.INFO, "<6>"),
        (logging.DEBUG, "<7>"),
    ],
)
def test_journal_prefixes(restore_root, level, prefix):
    buf = io.StringIO()
    logsetup.setup("grc-hil run", logging.DEBUG, stream=buf, environ={"JOURNAL_STREAM": "8:1234"})
    logging.getLogger("grc_hil.test").log(level, "axis x: stale")
    line = buf.getvalue()
    assert line.startswith(prefix + "grc-hil run: ") and line.rstrip().endswith("axis x: stale")


def test_every_line_of_a_traceback_is_prefixed(restore_root):
    buf = io.StringIO()
    logsetup.setup("grc-hil run", stream=buf, environ={"JOURNAL_STREAM": "8:1"})
    try:
        raise ValueError("boom")
    except ValueError:
        logging.getLogger("grc_hil.test").exception("failed")
    lines = buf.getvalue().rstrip("\n").split("\n")
    assert len(lines) > 2 and all(ln.startswith("<3>") for ln in lines), lines


def test_plain_without_journal(restore_root):
    buf = io.StringIO()
    logsetup.setup("grc-hil run", stream=buf, environ={})
    logging.getLogger("grc_hil.test").error("bad")
    assert buf.getvalue() == "grc-hil run: ERROR bad\n"


@pytest.mark.slow
def test_run_under_journal_stream_prints_error_with_prefix(tmp_path):
    """The daemon itself: an error line (here the realtime setting it cannot apply, logged
    at startup by a failing bus) starts with <3> when JOURNAL_STREAM is set."""
    code = (
        "import logging, sys\n"
        "from grc_hil.runtime import logsetup\n"
        "logsetup.setup('grc-hil run', 'info')\n"
        "logging.getLogger('grc_hil.x').error('device fault on x')\n"
        "logging.getLogger('grc_hil.x').info('running')\n"
    )
    env = {"JOURNAL_STREAM": "9:42", "PATH": "/usr/bin:/bin"}
    import os

    env["PYTHONPATH"] = os.pathsep.join(sys.path)
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert out.stderr.splitlines() == [
        "<3>grc-hil run: ERROR device fault on x",
        "<6>grc-hil run: INFO running",
    ]
    env.pop("JOURNAL_STREAM")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60)
    assert out.stderr.splitlines()[0] == "grc-hil run: ERROR device fault on x"
