"""The therapist's verdicts in the session store (schema v6): validated by field, one per
trial (a new one replaces the last), counted in the trends apart from previews, exported
(the note blanked when notes stay in the clinic), and added to an older database."""

from __future__ import annotations

import csv
import sqlite3

import pytest

from sessions import SessionStore, SessionStoreError
from sessions.export import export
from sessions.review import patient_trends
from sessions.schema import SCHEMA_VERSION, migrate, schema_version


@pytest.fixture
def store(tmp_path):
    s = SessionStore(tmp_path / "s.db")
    s.create_patient("P-0001", "right")
    s.register_glove("G-1", "1.0.0")
    yield s
    s.close()


def _trial(store, kind: str, success: bool | None = None) -> int:
    session = store.start_session("P-0001", "G-1", operator="ther", device_kind=kind)
    trial = store.start_trial(session.id, "cylinder", "glue_jar", policy_name="p",
                              policy_version="1")
    store.end_trial(trial.id, status="completed", success=success, peak_force_n=12.0)
    return trial.id


def test_verdicts_are_validated_stored_and_replaced(store) -> None:
    tid = _trial(store, "hardware")
    for kwargs, field in (({"outcome": "maybe"}, "outcome"),
                          ({"outcome": "held", "pain": 11}, "pain"),
                          ({"outcome": "held", "fatigue": -1}, "fatigue"),
                          ({"outcome": "held", "pain": 2.5}, "pain")):
        with pytest.raises(SessionStoreError, match=field):
            store.record_verdict(tid, judged_by="ther", **kwargs)
    assert store.verdict(tid) is None
    first = store.record_verdict(tid, "dropped", judged_by="ther", pain=3, note="tired")
    assert (first.outcome, first.pain, first.fatigue, first.note) == ("dropped", 3, None,
                                                                      "tired")
    store.record_verdict(tid, "held", judged_by="ther-b")
    again = store.verdict(tid)
    assert again is not None and (again.outcome, again.judged_by, again.note) == \
        ("held", "ther-b", None)


def test_a_running_trial_cannot_be_judged(store) -> None:
    session = store.start_session("P-0001", "G-1", operator="ther", device_kind="hardware")
    trial = store.start_trial(session.id, "cylinder", "glue_jar", policy_name="p",
                              policy_version="1")
    with pytest.raises(SessionStoreError, match="still running"):
        store.record_verdict(trial.id, "held", judged_by="ther")


def test_trends_count_verdicts_with_previews_apart(store) -> None:
    _trial(store, "sim", success=True)
    glove = _trial(store, "hardware")
    store.record_verdict(glove, "partly", judged_by="ther")
    points = {p.device_kind: p for p in patient_trends(store, "P-0001")}
    assert set(points) == {"sim", "hardware"}
    assert (points["sim"].n_success, points["sim"].n_judged) == (1, 0)
    g = points["hardware"]
    assert (g.n_trials, g.n_success, g.n_judged, g.n_held, g.n_partly) == (1, 0, 1, 0, 1)


def test_verdicts_are_exported_and_the_note_stays_when_asked(store, tmp_path) -> None:
    tid = _trial(store, "hardware")
    store.record_verdict(tid, "held", judged_by="ther", fatigue=4, note="named someone")
    sid = store.get_trial(tid).session_id
    store.log_event(sid, "note", 'patient said "it hurts", name: John Smith')
    store.log_event(sid, "operator_action", "armed")
    for include, note in ((True, "named someone"), (False, "")):
        files = export(store, tmp_path / f"out-{include}", patient_code="P-0001",
                       include_notes=include, exported_by="ther")
        with files["trial_verdicts"].open(newline="") as f:
            rows = list(csv.DictReader(f))
        assert [(r["trial_id"], r["outcome"], r["fatigue"], r["note"]) for r in rows] == \
            [(str(tid), "held", "4", note)]
        with files["events"].open(newline="") as f:
            details = {r["kind"]: r["detail"] for r in csv.DictReader(f)}
        assert details["operator_action"] == "armed"        # technical, kept
        assert (details["note"] == 'patient said "it hurts", name: John Smith') == include


def test_an_older_database_gains_the_verdicts_table(tmp_path) -> None:
    import sqlite_utils

    path = tmp_path / "old.db"
    db = sqlite_utils.Database(sqlite3.connect(path, isolation_level=None))
    migrate(db, target=5)
    assert "trial_verdicts" not in db.table_names()
    db.conn.close()
    with SessionStore(path) as s:
        assert "trial_verdicts" in s.db.table_names()
        assert schema_version(s.db) == SCHEMA_VERSION


def test_the_review_list_counts_a_glove_sessions_verdicts_not_its_own_success(store) -> None:
    """A real glove judges no grasp (success stays unknown): its session line counts what the
    therapist judged held, and each trial shows its verdict; a preview's counts its own."""
    from app.handlers.review import session_line, trial_mark
    from sessions.review import patient_sessions

    session = store.start_session("P-0001", "G-1", operator="ther", device_kind="hardware")
    ids = []
    for _ in range(3):
        t = store.start_trial(session.id, "cylinder", "glue_jar", policy_name="p",
                              policy_version="1")
        store.end_trial(t.id, status="completed")
        ids.append(t.id)
    store.record_verdict(ids[0], "held", judged_by="ther")
    store.record_verdict(ids[1], "partly", judged_by="ther")
    _trial(store, "sim", success=True)
    glove, sim = patient_sessions(store, "P-0001")
    assert session_line(glove).endswith(": 3 trial(s), 1 held by your verdict (2 judged)")
    assert [trial_mark(glove, t) for t in glove.trials] == ["held", "partly held",
                                                            "not judged"]
    assert session_line(sim).endswith(": 1 trial(s), 1 successful")
    assert [trial_mark(sim, t) for t in sim.trials] == ["success"]
