"""What the store keeps of a trial when something goes wrong. A database that refuses the
recorder's commit for a while (another program holding its write lock) neither loses the
trial's end nor hangs the station: the app says so with an alarm, the next grasp can start
once it is acknowledged, and the end is stored when the database frees up (before, the trial
stayed 'running' in the store and the station kept saying "A grasp is already running").
A trial that never started keeps no made-up peak force or duration."""

from __future__ import annotations

import sqlite3

import pytest

import app.handlers.trials as trials_handler
import sessions.db as sdb
from app import requests as rq
from glove.device import DeviceError
from tests.browser_util import wait_until
from tests.drill_util import handle, make_app


@pytest.fixture
def app(tmp_path, monkeypatch):
    monkeypatch.setattr(sdb, "BUSY_TIMEOUT_S", 0.2)     # every connection the app opens
    monkeypatch.setattr(trials_handler, "RECORD_WAIT_S", 1.0)
    a = make_app(tmp_path, operator="dr-busy", realtime=True)
    assert handle(a, rq.CreatePatient(client_id=-1, code="P-0801")) == "Patient P-0801 created."
    yield a
    a.stop()


def test_a_locked_database_delays_the_record_but_loses_nothing_and_hangs_nothing(app):
    runner = app.runners.sim
    handle(app, rq.Preview(client_id=-1, grasp="cylinder", object_name="glue_jar"))
    wait_until(lambda: runner.counters.periods > 3, timeout_s=30, what="the preview running")
    (trial_id,) = [t["id"] for t in app.store.db.query("SELECT id FROM trials")]
    other = sqlite3.connect(app.store.path, isolation_level=None)
    other.execute("BEGIN IMMEDIATE")                # a backup, a second program
    try:
        app.stop_alarms.stop_now("127.0.0.1", "button")
        wait_until(lambda: app.state.trial.phase == "idle", timeout_s=30,
                   what="the station back to idle")
        assert [a.message for a in app.state.alarms] == [
            "This trial's result could not be saved to the database yet (busy or full); the "
            "station keeps trying. Tell the engineer."]
    finally:
        other.execute("ROLLBACK")
        other.close()
    app.core.recorder.flush()
    wait_until(lambda: app.store.get_trial(trial_id).status == "stopped", timeout_s=30,
               what="the trial's end stored once the lock was gone")
    # Acknowledged, the next grasp starts.
    handle(app, rq.AcknowledgeAlarm(client_id=-1, alarm_id=app.state.alarms[0].id))
    handle(app, rq.Preview(client_id=-1, grasp="cylinder", object_name="glue_jar"))
    assert app.state.trial.phase == "running", app.state.message
    app.stop_alarms.stop_now("127.0.0.1", "button")
    wait_until(lambda: app.state.trial.phase == "idle", timeout_s=30, what="the second ended")


def test_a_trial_that_never_started_stores_no_peak_or_duration(app, monkeypatch):
    """The glove did not get ready: the trial is kept (stopped, with the reason), but with no
    peak force or duration, so the patient's trend of peak force does not average in a 0."""
    def not_ready(task):
        raise DeviceError("the glove did not arm")

    monkeypatch.setattr(app.runners.sim.device, "reset", not_ready)
    handle(app, rq.Preview(client_id=-1, grasp="cylinder", object_name="glue_jar"))
    wait_until(lambda: app.state.trial.phase == "idle", timeout_s=30, what="the trial ended")
    (row,) = list(app.store.db.query(
        "SELECT status, peak_force_n, duration_s, stop_reason FROM trials"))
    assert row["status"] == "stopped" and "did not arm" in row["stop_reason"]
    assert row["peak_force_n"] is None and row["duration_s"] is None


def test_an_alarm_before_any_session_is_stored_as_the_stations_and_acknowledged(app):
    """Before a patient's first grasp no session is open: an alarm then (a cable pulled after
    connecting) was only printed to the console; now it is the station's own event, and its
    acknowledgement is stored with it."""
    assert app.state.session_id is None
    app.core.raise_alarm("The glove's cable was pulled.", kind="link_lost", detail="EOF")
    (alarm,) = app.state.alarms
    (event,) = app.store.station_events()
    assert alarm.event_id == event.id and event.kind == "link_lost"
    assert event.detail == "The glove's cable was pulled. [EOF]" and event.operator == "dr-busy"
    handle(app, rq.AcknowledgeAlarm(client_id=-1, alarm_id=alarm.id))
    assert app.store.station_events()[0].acknowledged


def test_shutting_the_station_down_mid_grasp_stores_the_trial_as_stopped(tmp_path):
    """The glove is opened first and what its runner says last is stored before the loop
    ends (before, the loop stopped first and the trial was closed as interrupted)."""
    from sessions.store import SessionStore

    a = make_app(tmp_path, operator="dr-shutdown", realtime=True)
    handle(a, rq.CreatePatient(client_id=-1, code="P-0804"))
    handle(a, rq.Preview(client_id=-1, grasp="cylinder", object_name="glue_jar"))
    wait_until(lambda: a.runners.sim.counters.periods > 3, timeout_s=30,
               what="the preview running")
    a.stop()
    with SessionStore(tmp_path / "sessions.db") as store:
        (row,) = list(store.db.query("SELECT status, stop_reason FROM trials"))
    assert row == {"status": "stopped", "stop_reason": "operator stop"}


def test_a_verdict_on_an_earlier_trial_is_filed_with_that_trial(app):
    """A verdict given later (another session open, another trial live) is the earlier
    trial's event, in its own session: before, it went to whatever session and trial were
    open at the time."""
    store = app.store
    store.register_glove("G-9", "1.0.0")
    glove = store.start_session("P-0801", "G-9", operator="dr-busy", device_kind="hardware")
    earlier = store.start_trial(glove.id, "cylinder", "glue_jar", policy_name="p",
                                policy_version="1")
    store.end_trial(earlier.id, status="completed")
    store.end_session(glove.id)
    handle(app, rq.Preview(client_id=-1, grasp="cylinder", object_name="glue_jar"))
    wait_until(lambda: app.state.trial.phase == "running", timeout_s=30, what="a preview")
    live = app.state.session_id
    assert live is not None and live != glove.id
    said = handle(app, rq.RecordVerdict(client_id=-1, trial_id=earlier.id, outcome="held"))
    assert said.startswith("Verdict saved"), said
    (event,) = [e for e in store.events(session_id=glove.id) if e.kind == "operator_action"]
    assert event.trial_id == earlier.id and event.detail.startswith("verdict on trial")
    assert not [e for e in store.events(session_id=live) if "verdict" in e.detail]
    app.stop_alarms.stop_now("127.0.0.1", "button")
    wait_until(lambda: app.state.trial.phase == "idle", timeout_s=30, what="the preview ended")


def test_a_refusal_while_the_database_is_locked_is_kept_not_raised(app):
    """A wrong access code while another program holds the write lock: the security log's
    write raised into the request's handler (the refusal was lost and the handler cut
    short); now the recorder keeps it, with the time it happened, until the lock is gone."""
    other = sqlite3.connect(app.store.path, isolation_level=None)
    other.execute("BEGIN IMMEDIATE")
    try:
        app.core.log_security("code_failed", "192.0.2.7", "browser 3: wrong access code")
    finally:
        other.execute("ROLLBACK")
        other.close()
    app.core.recorder.flush()
    (ev,) = app.store.security_events("code_failed")
    assert (ev.source, ev.detail) == ("192.0.2.7", "browser 3: wrong access code")


def test_while_the_database_refuses_writes_events_go_to_the_recorder_without_waiting(
        app, monkeypatch):
    """Each direct write waits the database's busy timeout on the app's loop (10 s): once
    one is refused, the app's next events and refusals go straight to the recorder for a
    while, instead of holding the loop again for each (a locked database during a
    protocol's end held it about 50 s)."""
    tried: list[str] = []
    direct = app.store.log_security_event

    def counted(kind: str, source: str, detail: str = ""):
        tried.append(kind)
        return direct(kind, source, detail)

    monkeypatch.setattr(app.store, "log_security_event", counted)
    other = sqlite3.connect(app.store.path, isolation_level=None)
    other.execute("BEGIN IMMEDIATE")
    try:
        app.core.log_security("code_failed", "192.0.2.8", "browser 4: wrong access code")
        app.core.log_security("code_failed", "192.0.2.8", "browser 4: wrong access code")
        assert app.core.log_event("operator_action", "a note while locked") is None
    finally:
        other.execute("ROLLBACK")
        other.close()
    assert tried == ["code_failed"]          # only the first was tried directly
    app.core.recorder.flush()
    assert len(app.store.security_events("code_failed")) == 2
    assert [e.detail for e in app.store.station_events()] == ["a note while locked"]
