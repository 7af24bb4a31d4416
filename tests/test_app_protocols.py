"""Exercise protocols on the emulated glove (app/handlers/protocols.py): repetitions run one
after another with their rests, each a stored trial of the run; Stop in the second of three
ends the protocol there (the first stays completed, the second stopped, no third starts);
values out of range are refused by the form's label; the store refuses a bad protocol by
its field."""

from __future__ import annotations

import time

import pytest

from app import requests as rq
from sessions.errors import SessionStoreError
from sessions.store import SessionStore
from sessions.store_protocols import ExerciseProtocol
from tests.browser_util import assert_plain_words, wait_until
from tests.drill_util import (
    connect_glove,
    handle,
    make_app,
    prepare_patient_and_calibration,
    protocol_request,
)

HOLD_S, REST_S = 4.0, 1.5


@pytest.fixture
def app(tmp_path):
    a = make_app(tmp_path, operator="dr-protocol")
    yield a
    a.stop()


def _protocol(**kw: object) -> rq.StartProtocol:
    return protocol_request(**{"repetitions": 3, "hold_s": HOLD_S, "rest_s": REST_S, **kw})


def test_bad_protocols_are_refused_by_name(tmp_path):
    store = SessionStore(tmp_path / "s.db")
    try:
        with pytest.raises(SessionStoreError, match="hold_s.*>= 3.0"):
            ExerciseProtocol("cylinder", "glue_jar", hold_s=1.0).checked()
        with pytest.raises(SessionStoreError, match="repetitions.*at most 100"):
            ExerciseProtocol("cylinder", "glue_jar", repetitions=101).checked()
        with pytest.raises(SessionStoreError, match="repetitions.*integer"):
            ExerciseProtocol("cylinder", "glue_jar", repetitions=2.5).checked()  # type: ignore[arg-type]
        with pytest.raises(SessionStoreError, match="rest_s.*finite"):
            ExerciseProtocol("cylinder", "glue_jar", rest_s=float("nan")).checked()
        with pytest.raises(SessionStoreError, match="grasp_type"):
            ExerciseProtocol("fist", "glue_jar").checked()
    finally:
        store.close()


@pytest.mark.slow
def test_three_repetitions_with_a_stop_in_the_second(app):
    prepare_patient_and_calibration(app)
    msg = handle(app, _protocol(hold_s=1.0))
    assert msg == "Protocol not started: Hold (s): must be >= 3.0, got 1.0", msg
    msg = handle(app, _protocol(confirmed=False))
    assert msg.startswith("Protocol not started: Connect the glove first") or \
        msg == "Protocol not started: Confirm before the glove moves.", msg
    connect_glove(app, "emulator")

    handle(app, _protocol())
    p = app.state.protocol
    assert p.phase == "grasping" and (p.repetition, p.repetitions) == (1, 3), (p, app.state)
    wait_until(lambda: app.state.protocol.phase == "resting", timeout_s=HOLD_S + 20,
               what="first repetition done")
    assert app.state.protocol.done == 1 and app.state.protocol.repetition == 2
    # While it runs (at rest too), nothing else may start or change the patient.
    assert handle(app, rq.RunOnGlove(client_id=-1, grasp="cylinder", object_name="glue_jar",
                                     confirmed=True)).startswith(
        "An exercise protocol is running"), app.state.message
    assert handle(app, rq.CreatePatient(client_id=-1, code="P-0999")).startswith(
        "Wait for the grasp (or the exercise protocol) to end"), app.state.message
    assert handle(app, _protocol()) == "A protocol is already running."
    wait_until(lambda: app.state.protocol.phase == "grasping"
               and app.state.trial.phase == "running", timeout_s=REST_S + 10,
               what="second repetition under way")
    time.sleep(1.0)
    assert app.stop_alarms.stop_now("127.0.0.1", "button") == "Stopped: the glove is opening."
    wait_until(lambda: app.state.protocol.phase == "ended", timeout_s=15,
               what="protocol ended by the stop")
    time.sleep(REST_S + 1.0)                 # no third repetition starts after the rest
    assert app.wait_idle()
    p = app.state.protocol
    assert p.phase == "ended" and p.done == 1, p
    assert "1 of 3 repetitions done" in p.words and "repetition 2" in p.words, p.words
    assert_plain_words(p.words)

    app.core.recorder.flush()   # the end goes through the recorder
    run = app.store.protocol_run(p.run_id)
    assert run.status == "stopped" and run.started_by == "dr-protocol"
    assert [(r.repetition, r.status) for r in run.repetitions] == [(1, "completed"),
                                                                   (2, "stopped")]
    assert run.protocol == ExerciseProtocol("cylinder", "glue_jar", 3, 1, HOLD_S, REST_S, 30.0)
    sid = app.state.session_id
    assert sid is not None
    trials = list(app.store.db.query("SELECT id, status FROM trials WHERE session_id = ?"
                                     " ORDER BY id", (sid,)))
    assert [(t["id"], t["status"]) for t in trials] == [
        (r.trial_id, r.status) for r in run.repetitions], trials
    details = [e.detail for e in app.store.events(session_id=sid)]
    assert any("protocol" in d and "started" in d for d in details), details
    assert any("protocol" in d and "stopped" in d for d in details), details


def test_a_run_in_the_store_and_one_a_crash_left_running(tmp_path):
    path = tmp_path / "s.db"
    live = SessionStore(path)
    live.create_patient("P-0001", "right")
    live.register_glove("G-1", "1")
    s = live.start_session("P-0001", "G-1", operator="t", device_kind="emulator")
    spec = ExerciseProtocol("cylinder", "glue_jar", repetitions=2, hold_s=4.0, rest_s=1.0)
    run = live.start_protocol_run(s.id, spec, started_by="dr-a")
    assert run.status == "running" and run.protocol == spec and run.repetitions == ()
    t1 = live.start_trial(s.id, "cylinder", "glue_jar", policy_name="p", policy_version="1")
    live.add_repetition(run.id, t1.id, 1, 1)
    with pytest.raises(SessionStoreError):      # one trial is one repetition
        live.add_repetition(run.id, t1.id, 1, 2)
    live.end_trial(t1.id, status="completed", success=True)
    t2 = live.start_trial(s.id, "cylinder", "glue_jar", policy_name="p", policy_version="1")
    live.add_repetition(run.id, t2.id, 1, 2)
    assert [(r.repetition, r.status) for r in live.protocol_run(run.id).repetitions] == [
        (1, "completed"), (2, "running")]
    live.db.conn.close()                        # the process dies mid-repetition
    import os
    os.close(live._lock_file)
    after = SessionStore(path)
    try:
        r = after.protocol_run(run.id)
        assert r.status == "interrupted" and "crash" in (r.end_reason or "")
        assert r.completed == 1 and [x.status for x in r.repetitions] == ["completed",
                                                                         "interrupted"]
        with pytest.raises(SessionStoreError, match="has ended"):
            after.end_protocol_run(run.id, "completed")
    finally:
        after.close()
