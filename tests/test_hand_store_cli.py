"""`exoglove calibrate --procedure hand --patient CODE` stores the identified hand as the
patient's next version (issue 19), run as the user runs it: its own process, the physics
emulator with a known stiff hand behind a pseudo-terminal, the session database on disk."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest

from app.cli import main
from sessions import SessionStore
from sim.hand_profile import write_hand_profile
from sim.model import PatientProfile

STIFF = PatientProfile(0.5, 1.0 / 3, 0.5 / 3, 0.002)   # as tests/test_hand_identification.py


def test_calibrate_hand_stores_the_result_for_the_patient(tmp_path):
    db = tmp_path / "s.db"
    with SessionStore(db) as store:
        store.create_patient("P-0042", "right")
    hand = write_hand_profile(tmp_path / "stiff.toml", STIFF, comment="stiff hand")
    done = subprocess.run([sys.executable, "-m", "app.cli", "calibrate", "--glove", "emulator",
                           "--procedure", "hand", "--hand", str(hand), "--patient", "P-0042",
                           "--db", str(db), "--operator", "dr-test", "--json"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    out = json.loads(done.stdout)
    assert out["status"] == "identified"
    stored = out["stored"]
    assert stored["patient"] == "P-0042" and stored["version"] == 1 and stored["active"]
    assert "stored as hand version 1 of P-0042" in done.stderr
    with SessionStore(db) as store:
        rec = store.active_hand("P-0042")
        assert rec is not None and rec.id == stored["hand_id"]
        assert (rec.glove_identity, rec.operator, rec.status) == (
            out["glove"], "dr-test", "identified")
        assert rec.firmware_version is not None
        fields = {"mcp": "mcp_stiffness_nm_per_rad", "pip": "pip_stiffness_nm_per_rad",
                  "dip": "dip_stiffness_nm_per_rad", "damping": "joint_damping_nms_per_rad"}
        for group, field in fields.items():
            e = out["estimates"][group]
            assert rec.profile[field] == e["value"]
            assert rec.intervals[field] == (e["lo"], e["hi"])
        assert rec.identification.to_dict() == out["identification"]
        # What was stored is the stiff hand (the identification's own test holds it to 15 %).
        assert rec.profile["mcp_stiffness_nm_per_rad"] == pytest.approx(
            STIFF.mcp_stiffness_nm_per_rad, rel=0.15)
        print(f"stored stiff hand: {rec.profile} intervals {rec.intervals}")


def test_an_unknown_patient_is_refused_before_any_sweep(tmp_path, capsys):
    db = tmp_path / "s.db"
    SessionStore(db).close()
    code = main(["calibrate", "--glove", "emulator", "--procedure", "hand", "--patient",
                 "P-0404", "--db", str(db)])
    assert code == 2
    assert "patient 'P-0404' not found" in capsys.readouterr().err
    with SessionStore(db) as store:   # no glove was reached, nothing stored
        assert store.db.execute("SELECT COUNT(*) FROM gloves").fetchone()[0] == 0
        assert store.db.execute("SELECT COUNT(*) FROM hand_identifications").fetchone()[0] == 0


def test_patient_is_only_for_the_hand_procedure(tmp_path, capsys):
    code = main(["calibrate", "--glove", "emulator", "--procedure", "fsr", "--patient",
                 "P-0042", "--db", str(tmp_path / "s.db")])
    assert code == 2
    assert "--hand, --patient and --finger-rest-deg are for --procedure hand" in (
        capsys.readouterr().err)


@pytest.mark.parametrize("rest, said", [
    ("20", "--finger-rest-deg must be two angles in degrees, MCP,IP"),
    ("20,x", "--finger-rest-deg must be two angles in degrees, MCP,IP"),
    ("95,10", "the MCP rest must be in [0, 90] degrees, got 95"),
    ("20,-1", "the IP rest must be in [0, 90] degrees, got -1"),
])
def test_a_rest_angle_that_is_not_one_is_refused_before_any_sweep(tmp_path, capsys, rest, said):
    code = main(["calibrate", "--glove", "emulator", "--procedure", "hand",
                 "--finger-rest-deg", rest, "--db", str(tmp_path / "s.db")])
    assert code == 2
    assert said in capsys.readouterr().err
    assert not (tmp_path / "s.db").exists()
