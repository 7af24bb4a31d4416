"""Drill: the app process is killed mid-trial (SIGKILL). The database stays intact, the next
start marks the trial interrupted, and the glove's own watchdog releases it within 300 ms."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from sessions.store import SessionStore
from tests.drill_util import start_emulator

ROOT = Path(__file__).resolve().parents[1]
WATCHDOG_S = 0.3


def test_app_killed_mid_trial_db_intact_trial_interrupted_watchdog_releases(tmp_path):
    emu = start_emulator(tmp_path)
    db = tmp_path / "sessions.db"
    child = subprocess.Popen([sys.executable, "-m", "tests.drill_app_child", str(db), emu.port,
                              str(tmp_path)], cwd=ROOT, stdout=subprocess.PIPE, text=True,
                             bufsize=1)
    try:
        assert child.stdout is not None
        trial_id = None
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline:
            line = child.stdout.readline()
            assert line, "the app process ended before its trial ran"
            if line.startswith("running "):
                trial_id = int(line.split()[1])
                break
        assert trial_id is not None
        emu.wait_for("armed", timeout_s=5)
        n = len(emu.events)
        time.sleep(0.5)                       # mid-grasp: the glove is closing
        killed_at = time.monotonic()
        os.kill(child.pid, signal.SIGKILL)
        child.wait(timeout=10)
        assert child.returncode == -signal.SIGKILL

        # The glove: nobody commands it any more, so the firmware watchdog releases it.
        ev = emu.wait_for("watchdog", timeout_s=5.0, after=n)
        assert ev["t_us"] - ev["detail_us"] <= (WATCHDOG_S + 0.05) * 1e6
        assert ev["host_time_s"] - killed_at <= WATCHDOG_S + 1.0   # a timeout, not a speed claim
        emu.wait_for("released", timeout_s=10.0, after=n)

        # The database: intact, and the next start marks the trial interrupted.
        store = SessionStore(db)
        try:
            assert next(store.db.query("PRAGMA integrity_check"))["integrity_check"] == "ok"
            assert trial_id in store.recovered_trials
            trial = store.get_trial(trial_id)
            assert trial.status == "interrupted" and trial.ended_at
            assert "interrupted" in [e.kind for e in store.events(trial_id=trial_id)]
            n_samples = next(store.db.query("SELECT COUNT(*) AS n FROM samples WHERE "
                                            "trial_id = ?", (trial_id,)))["n"]
            assert n_samples >= 3      # what was recorded before the kill is kept
        finally:
            store.close()
    finally:
        if child.poll() is None:
            child.kill()
            child.wait()
        emu.stop()
