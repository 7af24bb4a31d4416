"""Schema migrations: from an empty file and from every earlier version, data kept."""

from __future__ import annotations

import sqlite3

import pytest

from glove.device import Fault, Mode
from sessions import SCHEMA_VERSION, SchemaError, SessionStore
from sessions.schema import (
    MIGRATIONS,
    SAMPLE_DATA_COLUMNS,
    lookup_rows,
    migrate,
    schema_version,
)
from sessions.store import connect

TABLES = {"patients", "patient_changes", "gloves", "calibrations", "sessions", "session_calibrations", "trials",
          "samples", "events"}


def test_ships_more_than_one_version() -> None:
    assert SCHEMA_VERSION == len(MIGRATIONS) >= 2


def test_migrates_empty_file_to_latest(tmp_path) -> None:
    store = SessionStore(tmp_path / "s.db")
    assert store.schema_version == SCHEMA_VERSION
    assert TABLES <= set(store.db.table_names())
    assert {"acknowledged", "acknowledged_by"} <= set(store.db["events"].columns_dict)
    assert "trials_session" in {i.name for i in store.db["trials"].indexes}
    assert next(store.db.query("PRAGMA foreign_keys"))["foreign_keys"] == 1
    assert next(store.db.query("PRAGMA journal_mode"))["journal_mode"] == "wal"
    store.close()
    # Opening again applies nothing.
    db = connect(tmp_path / "s.db")
    assert migrate(db) == []


def _fill_v1(db) -> None:
    """Rows written with plain SQL valid at version 1."""
    limits = ", ".join(["13.0"] * 5 + ["0.35"])
    cols = ("thumb_force_max_n, index_force_max_n, middle_force_max_n, ring_force_max_n,"
            " little_force_max_n, thumb_cmc_torque_max_nm")
    db.execute(f"INSERT INTO patients (code, hand_side, {cols}, created_at, updated_at)"
               f" VALUES ('P-0001', 'left', {limits}, 't0', 't0')")
    db.execute("INSERT INTO gloves (identity, firmware_version, created_at)"
               " VALUES ('G-1', '0.9', 't0')")
    db.execute("INSERT INTO sessions (patient_id, glove_id, operator, device_kind,"
               " firmware_version, started_at) VALUES (1, 1, 'op', 'hardware', '0.9', 't0')")
    db.execute("INSERT INTO trials (session_id, grasp_type, object_name, policy_name,"
               " policy_version, status, started_at, ended_at, success)"
               " VALUES (1, 'tip', 'pen', 'ddpg', '1', 'completed', 't0', 't1', 1)")
    db.execute("INSERT INTO events (session_id, trial_id, kind, detail, created_at)"
               " VALUES (1, 1, 'safety_stop', 'stop pressed', 't1')")


@pytest.mark.parametrize("start", range(SCHEMA_VERSION))
def test_migrates_from_each_earlier_version(tmp_path, start: int) -> None:
    db = connect(tmp_path / "old.db")
    assert migrate(db, target=start) == list(range(1, start + 1))
    if start >= 1:
        _fill_v1(db)
    db.conn.close()

    store = SessionStore(tmp_path / "old.db")
    assert store.schema_version == SCHEMA_VERSION
    if start >= 1:
        assert store.get_patient("P-0001").hand_side == "left"
        trial = store.get_trial(1)
        assert (trial.status, trial.success) == ("completed", True)
        (event,) = store.events(session_id=1)
        assert event.detail == "stop pressed" and event.acknowledged is False
        assert store.acknowledge_event(event.id, "reviewer").acknowledged
    ok = next(store.db.query("PRAGMA integrity_check"))["integrity_check"]
    assert ok == "ok"


def test_refuses_newer_schema(tmp_path) -> None:
    SessionStore(tmp_path / "s.db").close()
    raw = sqlite3.connect(tmp_path / "s.db")
    raw.execute(f"PRAGMA user_version = {SCHEMA_VERSION + 1}")
    raw.close()
    with pytest.raises(SchemaError, match="newer"):
        SessionStore(tmp_path / "s.db")


def test_readonly_refuses_unmigrated_file(tmp_path) -> None:
    db = connect(tmp_path / "old.db")
    migrate(db, target=1)
    db.conn.close()
    with pytest.raises(SchemaError, match="migrate"):
        SessionStore(tmp_path / "old.db", readonly=True)
    assert schema_version(connect(tmp_path / "old.db")) == 1  # untouched


def test_foreign_keys_enforced(tmp_path) -> None:
    store = SessionStore(tmp_path / "s.db")
    with pytest.raises(sqlite3.IntegrityError):
        store.db.execute("INSERT INTO trials (session_id, grasp_type, object_name,"
                         " policy_name, policy_version, started_at)"
                         " VALUES (99, 'tip', 'pen', 'p', '1', 't')")


def _fill_v3_as_recorded(db) -> None:
    """Rows as the version-3 software wrote them: a simulated glove's firmware 'n/a', empty
    notes and stop reasons as '', and sample times summed from the sim's 1 ms steps (first
    sample after one 100 ms control period, so at 0.1 s and drifting)."""
    _fill_v1(db)
    db.execute("UPDATE patients SET notes = ''")
    db.execute("INSERT INTO gloves (identity, firmware_version, created_at)"
               " VALUES ('sim', 'n/a', 't0')")
    db.execute("INSERT INTO sessions (patient_id, glove_id, operator, device_kind,"
               " firmware_version, notes, started_at) VALUES (1, 2, 'op', 'sim', 'n/a', '', 't0')")
    db.execute("INSERT INTO trials (session_id, grasp_type, object_name, policy_name,"
               " policy_version, status, stop_reason, duration_s, started_at)"
               " VALUES (2, 'cylinder', 'jar', 'ddpg', '1', 'completed', '', 3.9, 't0')")
    db.execute("INSERT INTO events (session_id, trial_id, kind, detail, faults, created_at)"
               " VALUES (2, 2, 'fault', '', 10, 't1')")
    db.execute("INSERT INTO patient_changes (patient_id, field, old_value, new_value,"
               " changed_by, changed_at) VALUES (1, 'notes', 'old', '', 'op', 't1')")
    cols = ", ".join(SAMPLE_DATA_COLUMNS)
    values = ", ".join("1" if c.endswith("_mode") else "2" if c == "faults" else "0.5"
                       for c in SAMPLE_DATA_COLUMNS)
    t, times = 0.0, []
    for _period in range(40):
        for _step in range(100):
            t += 0.001
        times.append(t)
    assert times[-1] != 4.0  # the drift the issue saw (3.99999999999967)
    db.conn.executemany(f"INSERT INTO samples (trial_id, t_s, {cols}) VALUES (2, ?, {values})",
                        [(x,) for x in times])
    db.conn.commit()  # executemany opened a transaction


def test_v4_migrates_a_recorded_v3_file(tmp_path) -> None:
    db = connect(tmp_path / "v3.db")
    assert migrate(db, target=3) == [1, 2, 3]
    _fill_v3_as_recorded(db)
    sample_ids = [r["id"] for r in db.query("SELECT id FROM samples ORDER BY id")]
    db.conn.close()

    store = SessionStore(tmp_path / "v3.db")
    assert store.schema_version == SCHEMA_VERSION >= 4
    q = store.db.query
    # Exact time: integer microseconds from the trial's first sample, which is at 0.
    rows = list(q("SELECT id, t_us, t_s FROM samples WHERE trial_id = 2 ORDER BY t_us"))
    assert [r["id"] for r in rows] == sample_ids
    assert [r["t_us"] for r in rows] == [k * 100_000 for k in range(40)]
    assert [r["t_s"] for r in rows] == [k * 100_000 / 1_000_000 for k in range(40)]
    assert store.get_trial(2).device_t0_us == 100_000
    assert store.get_trial(2).duration_s == 3.9
    assert store.get_trial(1).device_t0_us is None  # no samples
    # NULL, not placeholders; the records still give "" for absent text.
    assert next(q("SELECT firmware_version FROM gloves WHERE identity = 'sim'"))[
        "firmware_version"] is None
    assert store.get_glove("G-1").firmware_version == "0.9"
    raw = next(q("SELECT s.firmware_version, s.notes, t.stop_reason, e.detail FROM sessions s"
                 " JOIN trials t ON t.session_id = s.id JOIN events e ON e.trial_id = t.id"
                 " WHERE s.id = 2"))
    assert raw == {"firmware_version": None, "notes": None, "stop_reason": None, "detail": None}
    assert next(q("SELECT notes FROM patients"))["notes"] is None
    assert next(q("SELECT new_value FROM patient_changes"))["new_value"] is None
    assert store.get_session(2).notes == "" and store.get_trial(2).stop_reason == ""
    assert store.get_session(2).firmware_version is None
    with pytest.raises(sqlite3.IntegrityError, match="CHECK"):
        store.db.execute("UPDATE trials SET stop_reason = '' WHERE id = 2")
    # Lookups and the views over them.
    assert dict((r["value"], r["name"]) for r in q("SELECT * FROM modes")) == {
        m.value: m.name for m in Mode}
    assert [r["fault"] for r in q("SELECT fault FROM event_faults ORDER BY bit")] == [
        "OVER_FORCE", "STALL"]
    named = next(q("SELECT index_mode_name, fault_names FROM samples_named LIMIT 1"))
    assert named == {"index_mode_name": "FORCE", "fault_names": "OVER_FORCE"}
    # Indexes, keys and the file itself survived the table rebuilds.
    assert {"samples_trial_t"} <= {i.name for i in store.db["samples"].indexes}
    assert store.db["samples"].indexes[0].columns == ["trial_id", "t_us"]
    assert {"trials_session", "trials_status"} <= {i.name for i in store.db["trials"].indexes}
    assert "sessions_patient_started" in {i.name for i in store.db["sessions"].indexes}
    assert {"events_session", "events_trial"} <= {i.name for i in store.db["events"].indexes}
    assert list(q("PRAGMA foreign_key_check")) == []
    assert next(q("PRAGMA foreign_keys"))["foreign_keys"] == 1
    assert next(q("PRAGMA integrity_check"))["integrity_check"] == "ok"
    with pytest.raises(sqlite3.IntegrityError):
        store.db.execute("INSERT INTO events (session_id, kind, created_at)"
                         " VALUES (99, 'note', 't')")
    store.close()


def test_lookups_follow_the_enums() -> None:
    rows = lookup_rows()
    assert rows["modes"] == [(0, "OFF"), (1, "FORCE"), (2, "POSITION"), (3, "RELEASE")]
    assert [b for b, _ in rows["faults"]] == [1 << i for i in range(len(rows["faults"]))]
    assert {n for _, n in rows["faults"]} == {f.name for f in Fault if f.value}
