"""The session store: patients, gloves, calibrations, sessions, trials, events; bad input."""

from __future__ import annotations

import pytest

from sessions import NotFoundError, SessionStore, SessionStoreError


@pytest.fixture
def store(tmp_path):
    s = SessionStore(tmp_path / "s.db")
    yield s
    s.close()


@pytest.fixture
def session(store):
    store.create_patient("P-0001", "right")
    store.register_glove("G-1", "1.0.0")
    return store.start_session("P-0001", "G-1", operator="therapist-a", device_kind="hardware")


def test_patient_limits_default_to_device_and_validate(store) -> None:
    p = store.create_patient("P-0001", "left", notes="C6 injury", force_limits={"index": 9.5},
                             range_limits_frac={"little": 0.6})
    assert p.force_limits == (13.0, 9.5, 13.0, 13.0, 13.0, 0.35)
    assert p.force_limit("index") == 9.5 and p.range_limits_frac[4] == 0.6
    assert store.get_patient("P-0001") == p
    q = store.update_patient("P-0001", force_limits={"thumb_cmc": 0.2}, notes="better",
                             changed_by="therapist-a")
    assert q.force_limits == (13.0, 9.5, 13.0, 13.0, 13.0, 0.2) and q.notes == "better"
    changes = store.patient_changes("P-0001")
    assert [(c.field, c.old_value, c.new_value, c.changed_by) for c in changes] == [
        ("thumb_cmc_torque_max_nm", "0.35", "0.2", "therapist-a"),
        ("notes", "C6 injury", "better", "therapist-a")]
    with pytest.raises(SessionStoreError, match="thumb_cmc"):
        store.update_patient("P-0001", force_limits={"thumb_cmc": 1.0}, changed_by="x")
    with pytest.raises(SessionStoreError, match="changed_by"):
        store.update_patient("P-0001", notes="n", changed_by="")
    assert store.get_patient("P-0001") == q and len(store.patient_changes("P-0001")) == 2
    assert [x.code for x in store.list_patients()] == ["P-0001"]


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"code": "John Smith"}, "patient code"),
    ({"code": "JohnSmith"}, "patient code"),          # no digit: looks like a name
    ({"code": "P"}, "patient code"),
    ({"code": "P-" + "1" * 40}, "patient code"),
    ({"code": "P-1'; DROP TABLE patients;--"}, "patient code"),
    ({"code": 42}, "patient code: must be a string"),
    ({"hand_side": "both"}, "hand_side"),
    ({"notes": "x" * 2001}, "notes: must be at most 2000"),
    ({"notes": None}, "notes: must be a string"),
    ({"force_limits": {"index": 14.0}}, r"force_limits\[index\]: must be <= 13"),
    ({"force_limits": {"thumb_cmc": 0.5}}, r"force_limits\[thumb_cmc\]"),
    ({"force_limits": {"index": "5"}}, r"force_limits\[index\]: must be a number"),
    ({"force_limits": {"index": float("nan")}}, "must be finite"),
    ({"force_limits": {"pinky": 5.0}}, "unknown actuator"),
    ({"force_limits": [1.0, 2.0]}, "must have 6 entries"),
    ({"range_limits_frac": {"index": 1.5}}, r"range_limits_frac\[index\]"),
])
def test_bad_patient_input_rejected_with_field_named(store, kwargs, match) -> None:
    args = {"code": "P-0001", "hand_side": "right", **kwargs}
    with pytest.raises(SessionStoreError, match=match):
        store.create_patient(args.pop("code"), args.pop("hand_side"), **args)
    assert store.list_patients() == []


def test_duplicate_and_unknown_patient(store) -> None:
    store.create_patient("P-0001", "right")
    with pytest.raises(SessionStoreError, match="already exists"):
        store.create_patient("P-0001", "left")
    with pytest.raises(NotFoundError, match="P-0002"):
        store.get_patient("P-0002")


def test_text_is_stored_verbatim_never_interpreted(store, session) -> None:
    tricky = "Robert'); DROP TABLE patients;-- \"quoted\""
    event = store.log_event(session.id, "note", tricky)
    assert event.detail == tricky
    assert store.get_patient("P-0001").code == "P-0001"


def test_calibrations_are_versioned_per_glove_and_kind(store) -> None:
    store.register_glove("G-1", "1.0.0")
    c1 = store.add_calibration("G-1", "current_force", {"r": [1.0, 0.1]}, operator="eng",
                               mape_pct=21.15, max_error=2.0, n_fit=135, n_validate=90)
    c2 = store.add_calibration("G-1", "current_force", {"r": [1.1, 0.1]}, operator="eng",
                               mape_pct=19.0)
    t1 = store.add_calibration("G-1", "current_torque", {"k": 0.01}, operator="eng",
                               mape_pct=10.25)
    assert (c1.version, c2.version, t1.version) == (1, 2, 1)
    assert t1.error_unit == "N·m" and c1.error_unit == "N"
    active = store.active_calibrations("G-1")
    assert (active["current_force"].id, active["current_torque"].id) == (c2.id, t1.id)
    assert store.activate_calibration(c1.id).active
    assert store.active_calibrations("G-1")["current_force"].id == c1.id
    assert [c.version for c in store.calibration_history("G-1", "current_force")] == [1, 2]
    assert store.get_calibration(c2.id).coefficients == {"r": [1.1, 0.1]}
    with pytest.raises(SessionStoreError, match="coefficients"):
        store.add_calibration("G-1", "fsr", {"a": float("nan")}, operator="eng")
    with pytest.raises(SessionStoreError, match="calibration kind"):
        store.add_calibration("G-1", "magic", {"a": 1}, operator="eng")
    with pytest.raises(NotFoundError, match="glove 'G-9'"):
        store.add_calibration("G-9", "fsr", {"a": 1}, operator="eng")


def test_session_records_calibrations_and_firmware(store) -> None:
    store.create_patient("P-0001", "right")
    store.register_glove("G-1", "1.0.0")
    cal = store.add_calibration("G-1", "fsr", {"a": 1}, operator="eng")
    s = store.start_session("P-0001", "G-1", operator="ther", device_kind="emulator")
    store.register_glove("G-1", "1.1.0")  # firmware updated later
    assert store.get_session(s.id).firmware_version == "1.0.0"
    assert store.get_glove("G-1").firmware_version == "1.1.0"
    assert [c.id for c in store.session_calibrations(s.id)] == [cal.id]
    with pytest.raises(SessionStoreError, match="device_kind"):
        store.start_session("P-0001", "G-1", operator="ther", device_kind="robot")  # type: ignore[arg-type]
    with pytest.raises(SessionStoreError, match="operator: must not be empty"):
        store.start_session("P-0001", "G-1", operator="  ", device_kind="sim")
    with pytest.raises(NotFoundError, match="P-0404"):
        store.start_session("P-0404", "G-1", operator="ther", device_kind="sim")


def test_trial_lifecycle_and_session_end(store, session) -> None:
    trial = store.start_trial(session.id, "cylinder", "water bottle", policy_name="ddpg",
                              policy_version="1.0", seed=3)
    assert trial.status == "running"
    with pytest.raises(SessionStoreError, match="still running"):
        store.end_session(session.id)
    done = store.end_trial(trial.id, status="stopped", success=False, stop_reason="stop button")
    assert (done.status, done.success, done.stop_reason) == ("stopped", False, "stop button")
    with pytest.raises(SessionStoreError, match="already ended"):
        store.end_trial(trial.id, status="completed")
    ended = store.end_session(session.id)
    assert ended.end_reason == "completed" and ended.ended_at
    with pytest.raises(SessionStoreError, match="already ended"):
        store.start_trial(session.id, "tip", "pen", policy_name="p", policy_version="1")


@pytest.mark.parametrize(("kwargs", "match"), [
    ({"grasp_type": "fist"}, "grasp_type"),
    ({"object_name": ""}, "object_name: must not be empty"),
    ({"policy_name": "x" * 65}, "policy_name: must be at most 64"),
    ({"policy_version": 1}, "policy_version: must be a string"),
    ({"seed": 1.5}, "seed: must be an integer"),
    ({"session_id": 999}, "session 999 not found"),
    ({"session_id": "1"}, "session id: must be an integer"),
])
def test_bad_trial_input_rejected(store, session, kwargs, match) -> None:
    args = {"session_id": session.id, "grasp_type": "tip", "object_name": "pen",
            "policy_name": "ddpg", "policy_version": "1.0", **kwargs}
    with pytest.raises(SessionStoreError, match=match):
        store.start_trial(args.pop("session_id"), args.pop("grasp_type"),
                          args.pop("object_name"), **args)


def test_bad_trial_result_rejected(store, session) -> None:
    trial = store.start_trial(session.id, "tip", "pen", policy_name="p", policy_version="1")
    for kwargs, match in [({"status": "running"}, "status"), ({"success": 1}, "success"),
                          ({"slip_m": -0.1}, "slip_m"), ({"peak_force_n": "high"}, "peak")]:
        with pytest.raises(SessionStoreError, match=match):
            store.end_trial(trial.id, **{"status": "completed", **kwargs})
    assert store.get_trial(trial.id).status == "running"


def test_events_log_and_acknowledge(store, session) -> None:
    trial = store.start_trial(session.id, "tip", "pen", policy_name="p", policy_version="1")
    e = store.log_event(session.id, "safety_stop", "over force", trial_id=trial.id, t_s=1.5,
                        faults=2)
    store.log_event(session.id, "operator_action", "armed")
    assert [x.kind for x in store.events(session_id=session.id)] == ["safety_stop",
                                                                     "operator_action"]
    store.acknowledge_event(e.id, "reviewer-b")
    assert [x.kind for x in store.events(unacknowledged_only=True)] == ["operator_action"]
    with pytest.raises(SessionStoreError, match="event kind"):
        store.log_event(session.id, "party", "")
    with pytest.raises(NotFoundError, match="session 77"):
        store.log_event(77, "note", "")


def test_the_stations_own_events_need_no_session(store, session) -> None:
    """A cable pulled before a patient's first grasp: stored with no session, listed apart,
    acknowledgeable like any other; it cannot name a trial (a trial has a session)."""
    e = store.log_event(None, "link_lost", "the glove's cable was pulled", operator="t")
    store.log_event(session.id, "operator_action", "armed")
    assert [(x.kind, x.session_id) for x in store.station_events()] == [("link_lost", None)]
    assert [x.kind for x in store.events(session_id=session.id)] == ["operator_action"]
    assert store.acknowledge_event(e.id, "reviewer-b").acknowledged
    trial = store.start_trial(session.id, "tip", "pen", policy_name="p", policy_version="1")
    with pytest.raises(SessionStoreError, match="trial id"):
        store.log_event(None, "fault", "", trial_id=trial.id)


def test_recovery_marks_dead_trials_but_spares_live_ones(tmp_path) -> None:
    path = tmp_path / "s.db"
    live = SessionStore(path)
    live.create_patient("P-0001", "right")
    live.register_glove("G-1", "1")
    s = live.start_session("P-0001", "G-1", operator="t", device_kind="sim")
    trial = live.start_trial(s.id, "tip", "pen", policy_name="p", policy_version="1")
    # Another store opened while this one is live leaves the trial alone.
    other = SessionStore(path)
    assert other.recovered_trials == () and other.get_trial(trial.id).status == "running"
    other.close()
    live.db.conn.close()  # the process "dies": connection and lock go away
    import os
    os.close(live._lock_file)
    after = SessionStore(path)
    assert after.recovered_trials == (trial.id,)
    t = after.get_trial(trial.id)
    assert t.status == "interrupted" and "crash" in t.stop_reason
    assert after.get_session(s.id).end_reason == "interrupted"
    assert [e.kind for e in after.events(trial_id=trial.id)] == ["interrupted"]


def test_archive_keeps_the_records_and_is_audited(store) -> None:
    store.create_patient("P-0001", "right")
    store.create_patient("P-0002", "left")
    a = store.set_archived("P-0001", True, changed_by="dr-a")
    assert a.archived and a.archived_at is not None
    assert [p.code for p in store.list_patients(include_archived=False)] == ["P-0002"]
    assert [p.code for p in store.list_patients()] == ["P-0001", "P-0002"]
    assert store.set_archived("P-0001", True, changed_by="dr-b") == a   # no second row
    r = store.set_archived("P-0001", False, changed_by="dr-b")
    assert not r.archived and r.force_limits == a.force_limits
    assert [(c.field, c.old_value, c.new_value, c.changed_by)
            for c in store.patient_changes("P-0001")] == [
        ("archived_at", None, a.archived_at, "dr-a"),
        ("archived_at", a.archived_at, None, "dr-b")]
    with pytest.raises(SessionStoreError, match="changed_by"):
        store.set_archived("P-0002", True, changed_by="")
    with pytest.raises(SessionStoreError):
        store.set_archived("P-9999", True, changed_by="dr-a")
    assert not store.get_patient("P-0002").archived
