"""`exoglove serve` and accounts (issue 21): a station nobody could sign in to is refused with
one line saying how to add an account; `--demo` needs none and leaves no database behind."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow
EXOGLOVE = [sys.executable, "-m", "app.cli"]


def test_serve_refuses_a_database_with_no_account(tmp_path) -> None:
    db = tmp_path / "s.db"
    done = subprocess.run([*EXOGLOVE, "serve", "--db", str(db), "--port", "8496",
                           "--policy", "scripted"], capture_output=True, text=True,
                          stdin=subprocess.DEVNULL, timeout=240)
    assert done.returncode == 2, done.stderr
    line = done.stderr.strip().splitlines()[-1]
    assert line.startswith("exoglove serve: error:") and "no operator account" in line \
        and "exoglove operator add" in line and "--demo" in line


def test_the_demo_keeps_nothing(tmp_path) -> None:
    env = {**os.environ, "TMPDIR": str(tmp_path)}
    proc = subprocess.Popen([*EXOGLOVE, "serve", "--demo", "--port", "8497", "--policy",
                             "scripted"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env, stdin=subprocess.DEVNULL)
    try:
        assert proc.stdout is not None
        deadline = time.monotonic() + 240
        lines = []
        while time.monotonic() < deadline:
            line = proc.stdout.readline()
            lines.append(line)
            if "ExoGlove running" in line or not line:
                break
        assert any("ExoGlove running" in x for x in lines), lines
        dbs = list(Path(tmp_path).glob("exoglove-demo-*/demo.db"))
        assert len(dbs) == 1, list(Path(tmp_path).iterdir())
    finally:
        proc.send_signal(signal.SIGTERM)   # how a service manager stops it
        time.sleep(0.05)
        proc.send_signal(signal.SIGTERM)   # and a second one, impatient, while it stops
        rest = proc.communicate(timeout=60)[0]
    assert not list(Path(tmp_path).glob("exoglove-demo-*")), "the demo left its database"
    # A stop in order, not an error (a second signal once cut the stop short: "exoglove
    # serve: error: release unlocked lock", or a traceback).
    assert proc.returncode == 128 + signal.SIGTERM and "error" not in rest, rest
