"""`exoglove calibrate` on the emulator: a whole procedure from the command line, stored as a
new version and applied."""

from __future__ import annotations

import json

from app.cli import main
from sessions.store import SessionStore


def test_calibrate_fsr_on_the_emulator_stores_and_applies(tmp_path, capsys):
    db = tmp_path / "sessions.db"
    argv = ["calibrate", "--glove", "emulator", "--procedure", "fsr", "--digit", "thumb",
            "--db", str(db), "--operator", "tester", "--json"]
    assert main(argv) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["kind"] == "fsr" and out["target"] == "thumb" and out["version"] == 1
    assert out["applied"] and out["table_target"] == 6
    assert out["mape_pct"] < 3.0 and out["n_validate"] == 80
    assert len(out["plot"]["points"]) == 200
    with SessionStore(db, readonly=True) as store:
        active = store.active_calibrations("EXOGLOVE-EMU-001")
    rec = active["fsr"]
    assert rec.operator == "tester" and rec.n_fit == out["n_fit"]
    assert rec.coefficients["sensors"]["thumb"]["table_y"] == out["table_y"]


def test_calibrate_refuses_a_bad_digit(tmp_path, capsys):
    argv = ["calibrate", "--glove", "emulator", "--procedure", "fsr", "--digit", "ring",
            "--db", str(tmp_path / "s.db")]
    assert main(argv) == 2
    assert "--digit for fsr" in capsys.readouterr().err
