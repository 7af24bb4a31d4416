"""Schema migrations: from an empty file and from every earlier version, data kept."""

from __future__ import annotations

import sqlite3

import pytest

from sessions import SCHEMA_VERSION, SchemaError, SessionStore
from sessions.schema import MIGRATIONS, migrate, schema_version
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
