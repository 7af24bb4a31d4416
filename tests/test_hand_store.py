"""A patient's identified hands in the session store (issue 19): versions per patient like a
glove's calibrations, the active one, roll back, failed runs kept with why, a trial naming
the hand it ran on, and bad input refused by field. Real SQLite in tmp_path."""

from __future__ import annotations

import dataclasses
import json
import math
import sqlite3

import pytest

from glove.calibration_hand_fit import (
    PROFILE_FIELDS,
    REST_FIELDS,
    REST_MAX_RAD,
    Estimate,
    HandIdentification,
)
from glove.device import Fault
from sessions import SessionStore, SessionStoreError
from sessions.schema import (
    HAND_PROFILE_FIELDS,
    HAND_REST_FIELDS,
    HAND_REST_MAX_RAD,
    SCHEMA_VERSION,
    interval_cols,
    migrate,
    schema_version,
)
from sim.model import PatientProfile

GLOVE = "EXOGLOVE-EMU-001"


def identified(mcp: float, damping: float = 0.002, half_width: float = 0.05,
               model: str = "proportional") -> HandIdentification:
    """A result as the fit returns it: PIP and DIP in the reference proportion, intervals
    ±half_width (relative)."""
    values = {"mcp": mcp, "pip": mcp * 2 / 3, "dip": mcp / 3, "damping": damping}
    hand = {k: Estimate(x, x * (1 - half_width), x * (1 + half_width),
                        "N·m·s/rad" if k == "damping" else "N·m/rad")
            for k, x in values.items()}
    return HandIdentification(status="identified", model=model, hand=hand, proportional=hand,
                              force_table="nominal", force_scale_rel_sd=0.05)


@pytest.fixture
def store(tmp_path):
    s = SessionStore(tmp_path / "s.db")
    s.create_patient("P-0001", "right")
    s.create_patient("P-0002", "left")
    s.register_glove(GLOVE, "1.2.0")
    yield s
    s.close()


def test_the_profile_columns_are_patient_profiles_fields():
    names = tuple(f.name for f in dataclasses.fields(PatientProfile))
    assert HAND_PROFILE_FIELDS + HAND_REST_FIELDS == names
    assert HAND_PROFILE_FIELDS == tuple(PROFILE_FIELDS.values())
    assert HAND_REST_FIELDS == REST_FIELDS and HAND_REST_MAX_RAD == REST_MAX_RAD


def test_a_hand_keeps_the_rest_angles_it_was_fitted_about(store):
    ident = dataclasses.replace(identified(0.1), finger_rest_rad=(0.89, 0.52))
    hand = store.add_hand_identification("P-0001", GLOVE, ident, operator="dr-a")
    again = store.get_hand_identification(hand.id)
    assert again.profile["finger_mcp_rest_rad"] == 0.89
    assert again.profile["finger_ip_rest_rad"] == 0.52
    assert again.identification.finger_rest_rad == (0.89, 0.52)
    assert PatientProfile(**again.profile).finger_mcp_rest_rad == 0.89
    with pytest.raises(ValueError, match="finger_mcp_rest_rad must be in"):
        HandIdentification.from_dict({**ident.to_dict(), "finger_rest_rad": [2.0, 0.5]})


def test_versions_active_hand_and_roll_back(store):
    assert store.active_hand("P-0001") is None
    first = store.add_hand_identification("P-0001", GLOVE, identified(0.03), operator="dr-a")
    assert (first.version, first.active, first.status, first.model) == (
        1, True, "identified", "proportional")
    assert first.profile == pytest.approx({"mcp_stiffness_nm_per_rad": 0.03,
                                           "pip_stiffness_nm_per_rad": 0.02,
                                           "dip_stiffness_nm_per_rad": 0.01,
                                           "joint_damping_nms_per_rad": 0.002,
                                           "finger_mcp_rest_rad": 0.0,
                                           "finger_ip_rest_rad": 0.0})
    assert first.intervals["mcp_stiffness_nm_per_rad"] == pytest.approx((0.0285, 0.0315))
    assert (first.glove_identity, first.firmware_version, first.operator) == (
        GLOVE, "1.2.0", "dr-a")
    assert first.created_at.endswith("Z") and first.patient_code == "P-0001"
    # The whole result comes back as it went in.
    assert first.identification == identified(0.03)
    # The profile the preview takes: PatientProfile's own fields.
    assert PatientProfile(**first.profile) == PatientProfile(0.03, 0.02, 0.01, 0.002)

    second = store.add_hand_identification("P-0001", GLOVE, identified(0.49), operator="dr-b")
    assert second.version == 2 and store.active_hand("P-0001") == second
    assert [h.active for h in store.hand_history("P-0001")] == [False, True]
    # Another patient's versions count on their own.
    other = store.add_hand_identification("P-0002", GLOVE, identified(0.1), operator="dr-a")
    assert other.version == 1 and store.active_hand("P-0001") == second

    back = store.activate_hand(first.id)
    assert back.active and store.active_hand("P-0001") == back
    assert not store.get_hand_identification(second.id).active
    assert store.active_hand("P-0002") == other


def test_a_failed_run_is_kept_with_its_reason_and_never_active(store):
    good = store.add_hand_identification("P-0001", GLOVE, identified(0.1), operator="dr-a")
    failed = HandIdentification(status="failed", reason="index stopped following its "
                                "position command (+1.6 mm for 1 s): a jam or a hard stop",
                                faults=int(Fault.STALL))
    rec = store.add_hand_identification("P-0001", GLOVE, failed, operator="dr-a")
    assert (rec.version, rec.status, rec.active, rec.profile, rec.faults) == (
        2, "failed", False, {}, int(Fault.STALL))
    assert rec.reason is not None and "jam" in rec.reason
    assert store.active_hand("P-0001") == good   # the failed run leaves the hand in use
    with pytest.raises(SessionStoreError, match="activate: only an identified hand"):
        store.add_hand_identification("P-0001", GLOVE, failed, operator="dr-a", activate=True)
    with pytest.raises(SessionStoreError, match="only an identified hand"):
        store.activate_hand(rec.id)
    with pytest.raises(SessionStoreError, match="identification reason: must not be empty"):
        store.add_hand_identification("P-0001", GLOVE, HandIdentification(status="cancelled"),
                                      operator="dr-a")
    assert len(store.hand_history("P-0001")) == 2


def _with(ident: HandIdentification, group: str, **change: float) -> HandIdentification:
    hand = dict(ident.hand)
    hand[group] = dataclasses.replace(hand[group], **change)
    return dataclasses.replace(ident, hand=hand)


@pytest.mark.parametrize(("ident", "match"), [
    (_with(identified(0.1), "mcp", value=-0.01, lo=-0.02),
     r"hand estimate mcp_stiffness_nm_per_rad: must be >= 0.0, got -0.01"),
    (_with(identified(0.1), "damping", value=math.nan),
     "hand estimate joint_damping_nms_per_rad: must be finite, got nan"),
    (_with(identified(0.1), "pip", hi=math.inf),
     "hand estimate pip_stiffness_nm_per_rad interval high: must be finite"),
    (_with(identified(0.1), "dip", lo=0.05),
     r"hand estimate dip_stiffness_nm_per_rad: 0.0333333 must lie in its interval"),
    (dataclasses.replace(identified(0.1), model="magic"), "identification model: must be one"),
    (dataclasses.replace(identified(0.1), hand={k: e for k, e in identified(0.1).hand.items()
                                                if k != "pip"}),
     "hand estimate pip_stiffness_nm_per_rad: missing"),
    (dataclasses.replace(identified(0.1), confidence=1.5),
     "identification confidence: must be below 1"),
    (dataclasses.replace(identified(0.1), force_scale_rel_sd=math.nan),
     "identification: must hold finite numbers only"),
])
def test_bad_results_are_refused_naming_the_field(store, ident, match):
    with pytest.raises(SessionStoreError, match=match):
        store.add_hand_identification("P-0001", GLOVE, ident, operator="dr-a")
    assert store.hand_history("P-0001") == []


def test_unknown_patient_glove_or_operator_is_refused(store):
    with pytest.raises(SessionStoreError, match="patient 'P-0099' not found"):
        store.add_hand_identification("P-0099", GLOVE, identified(0.1), operator="dr-a")
    with pytest.raises(SessionStoreError, match="glove 'G-404' not found"):
        store.add_hand_identification("P-0001", "G-404", identified(0.1), operator="dr-a")
    with pytest.raises(SessionStoreError, match="operator: must not be empty"):
        store.add_hand_identification("P-0001", GLOVE, identified(0.1), operator=" ")
    with pytest.raises(SessionStoreError, match="identification: must be a HandIdentification"):
        store.add_hand_identification("P-0001", GLOVE, {"status": "identified"},  # type: ignore[arg-type]
                                      operator="dr-a")


def test_the_table_itself_refuses_a_negative_estimate_and_two_active(store):
    """Checks in the schema too, for a writer that bypasses the store."""
    rec = store.add_hand_identification("P-0001", GLOVE, identified(0.1), operator="dr-a")
    f = HAND_PROFILE_FIELDS[0]
    lo, _ = interval_cols(f)
    with pytest.raises(sqlite3.IntegrityError, match="CHECK"):
        store.db.execute(f"UPDATE hand_identifications SET {f} = -1, {lo} = -2 WHERE id = ?",
                         (rec.id,))
    store.add_hand_identification("P-0001", GLOVE, identified(0.2), operator="dr-a",
                                  activate=False)
    with pytest.raises(sqlite3.IntegrityError, match="UNIQUE"):
        store.db.execute("UPDATE hand_identifications SET active = 1 WHERE patient_id = ?",
                         (rec.patient_id,))


def test_a_trial_names_the_hand_it_ran_on(store):
    hand = store.add_hand_identification("P-0001", GLOVE, identified(0.49), operator="dr-a")
    other = store.add_hand_identification("P-0002", GLOVE, identified(0.1), operator="dr-a")
    store.register_glove("sim", None)
    s = store.start_session("P-0001", "sim", operator="dr-a", device_kind="sim")
    t = store.start_trial(s.id, "cylinder", "glue_jar", policy_name="scripted",
                          policy_version="1", hand_id=hand.id)
    assert t.hand_id == hand.id and store.get_trial(t.id).hand_id == hand.id
    plain = store.start_trial(s.id, "cylinder", "glue_jar", policy_name="scripted",
                              policy_version="1")
    assert plain.hand_id is None
    with pytest.raises(SessionStoreError, match="hand_id: .* no identified hand of this"):
        store.start_trial(s.id, "cylinder", "glue_jar", policy_name="scripted",
                          policy_version="1", hand_id=other.id)


def test_an_older_database_gains_the_table(tmp_path):
    import sqlite_utils

    path = tmp_path / "old.db"
    db = sqlite_utils.Database(sqlite3.connect(path, isolation_level=None))
    migrate(db, target=6)
    db.execute("INSERT INTO patients (code, hand_side, thumb_force_max_n, index_force_max_n,"
               " middle_force_max_n, ring_force_max_n, little_force_max_n,"
               " thumb_cmc_torque_max_nm, created_at, updated_at)"
               " VALUES ('P-0007', 'right', 13, 13, 13, 13, 13, 0.35, 'x', 'x')")
    db.conn.close()
    with SessionStore(path) as s:
        assert schema_version(s.db) == SCHEMA_VERSION and "hand_identifications" in s.db.table_names()
        assert s.active_hand("P-0007") is None
        s.register_glove(GLOVE, None)
        rec = s.add_hand_identification("P-0007", GLOVE, identified(0.3), operator="dr-a")
        assert rec.firmware_version is None and s.active_hand("P-0007") == rec


def test_a_hand_stored_before_the_rest_angles_keeps_its_full_extension_rest(tmp_path):
    path = tmp_path / "v12.db"
    with SessionStore(path) as s:
        s.create_patient("P-0007", "right")
        s.register_glove(GLOVE, None)
        s.add_hand_identification("P-0007", GLOVE, identified(0.3), operator="dr-a")
    import sqlite_utils

    # Back to schema 12 as it was: the hand's row without the rest columns or their JSON key.
    db = sqlite_utils.Database(sqlite3.connect(path, isolation_level=None))
    row = next(db.query("SELECT identification_json FROM hand_identifications"))
    old_json = json.loads(row["identification_json"])
    del old_json["finger_rest_rad"]
    db.execute("UPDATE hand_identifications SET identification_json = ?",
               (json.dumps(old_json),))
    for f in HAND_REST_FIELDS:
        db.execute(f"ALTER TABLE hand_identifications DROP COLUMN {f}")
    db.execute("PRAGMA user_version = 12")
    db.conn.close()
    with SessionStore(path) as s:
        assert schema_version(s.db) == SCHEMA_VERSION
        hand = s.active_hand("P-0007")
        assert hand is not None and hand.identification.finger_rest_rad == (0.0, 0.0)
        profile = PatientProfile(**hand.profile)
        assert profile.mcp_stiffness_nm_per_rad == 0.3
        assert (profile.finger_mcp_rest_rad, profile.finger_ip_rest_rad) == (0.0, 0.0)
        with pytest.raises(sqlite3.IntegrityError):
            s.db.execute("UPDATE hand_identifications SET finger_ip_rest_rad = 1.6")


def test_the_patient_view_says_the_rest_a_hand_was_fitted_about(store):
    from app.words import hand_summary_words

    flexed = dataclasses.replace(identified(0.1), finger_rest_rad=(math.radians(20),
                                                                   math.radians(10)))
    rec = store.add_hand_identification("P-0001", GLOVE, flexed, operator="dr-a")
    assert ("about the fingers' rest at MCP 20°, PIP and DIP 10°. Previews use this hand."
            in hand_summary_words(rec))
    plain = store.add_hand_identification("P-0002", GLOVE, identified(0.1), operator="dr-a")
    assert "rest" not in hand_summary_words(plain)
