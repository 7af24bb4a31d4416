"""Exercise protocols when things go wrong (app/handlers/protocols.py), on the emulated glove
and a real SQLite file: a database that refuses writes (held locked by another connection,
or one store call failing as a locked database does) never starts a grasp late or outside
its record and never leaves a protocol under way; Stop as a repetition completes counts it
as the store does; a browser leaving, and the shutdown, are named as the end's reason; a
wall-clock jump does not cut a rest short.

One app serves the module (each app takes seconds to start); every test leaves it with no
protocol under way and no alarm. Its busy timeout is cut to BUSY_S so that a locked write
fails in a second, not ten."""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from app import requests as rq
from app.app import ExoGloveApp
from app.handlers import protocols
from app.handlers import trials as trials_handler
from policy.runner import RunnerSample, TrialResult
from sessions import db as sessions_db
from sessions.store import SessionStore
from sessions.store_protocols import ProtocolRun
from tests.browser_util import assert_plain_words, wait_until
from tests.drill_util import (
    connect_glove,
    handle,
    make_app,
    prepare_patient_and_calibration,
    protocol_request,
)

pytestmark = pytest.mark.slow

HOLD_S, REST_S = 3.0, 1.5
BUSY_S = 1.0
LOCKED = "database is locked"


def _protocol(**kw: object) -> rq.StartProtocol:
    return protocol_request(**{"repetitions": 2, "hold_s": HOLD_S, "rest_s": REST_S, **kw})


def _ready(tmp: Path) -> ExoGloveApp:
    app = make_app(tmp, operator="dr-faults")
    prepare_patient_and_calibration(app)
    connect_glove(app, "emulator")
    return app


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ExoGloveApp]:
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(sessions_db, "BUSY_TIMEOUT_S", BUSY_S)
        a = _ready(tmp_path_factory.mktemp("faults"))
    yield a
    a.stop()


@pytest.fixture(autouse=True)
def _clean(request: pytest.FixtureRequest) -> Iterator[None]:
    yield
    if "app" not in request.fixturenames:
        return
    a: ExoGloveApp = request.getfixturevalue("app")
    wait_until(lambda: not a.state.protocol.active and a.state.trial.phase == "idle",
               timeout_s=30, what="nothing under way after the test")
    for alarm in a.state.alarms:
        handle(a, rq.AcknowledgeAlarm(client_id=-1, alarm_id=alarm.id))


def _glove_trials(app: ExoGloveApp) -> set[int]:
    """The trials the glove runs from now on (those it sends samples of)."""
    seen: set[int] = set()
    assert app.glove_runner is not None
    app.glove_runner.add_listener(
        lambda item: seen.add(item.trial) if isinstance(item, RunnerSample) else None)
    return seen


def _fail(calls: list[int], which: set[int]) -> None:
    """Count a call; the ones numbered in `which` fail as a locked database does."""
    calls.append(len(calls) + 1)
    if calls[-1] in which:
        raise sqlite3.OperationalError(LOCKED)


def _ended(app: ExoGloveApp, timeout_s: float = 40.0) -> None:
    wait_until(lambda: app.state.protocol.phase == "ended", timeout_s=timeout_s,
               what=f"protocol ended ({app.state.protocol})")
    assert app.wait_idle()


def _stored_run(app: ExoGloveApp, run_id: int | None) -> ProtocolRun:
    """The run as stored, once the recorder has written what was queued (the end)."""
    assert run_id is not None
    app.core.recorder.flush()
    return app.store.protocol_run(run_id)


def test_a_rest_ending_on_a_locked_database_ends_the_protocol(app):
    """Defect: the tick retried the start every 0.25 s, so the grasp began whenever the lock
    went, late and unannounced. Now the protocol ends and its end is stored once it can."""
    ran = _glove_trials(app)
    handle(app, _protocol())
    wait_until(lambda: app.state.protocol.phase == "resting", timeout_s=30, what="a rest")
    run_id = app.state.protocol.run_id
    lock = sqlite3.connect(app.cfg.db_path, isolation_level=None)
    try:
        lock.execute("BEGIN IMMEDIATE")       # another program holds the write lock
        _ended(app, timeout_s=REST_S + 4 * BUSY_S + 5)
        p = app.state.protocol
        time.sleep(1.0)
        assert app.state.trial.phase == "idle" and len(ran) == 1, (app.state.trial, ran)
        assert app.store.protocol_run(run_id).status == "running"   # not written yet
    finally:
        lock.execute("ROLLBACK")
        lock.close()
    assert "1 of 2 repetitions done" in p.words and "database" in p.words, p.words
    assert "did not move" in p.words, p.words
    assert_plain_words(p.words)
    alarms = [a.message for a in app.state.alarms]
    assert any("did not move" in m for m in alarms), alarms
    wait_until(lambda: app.store.protocol_run(run_id).status == "stopped",
               timeout_s=10, what="the end stored once it could be")
    run = app.store.protocol_run(run_id)
    assert "Ended before repetition 2" in (run.end_reason or ""), run.end_reason
    assert [(r.repetition, r.status) for r in run.repetitions] == [(1, "completed")]
    time.sleep(REST_S)
    assert len(ran) == 1 and app.state.trial.phase == "idle", ran


def test_a_first_repetition_the_store_refuses_ends_the_protocol(app, monkeypatch):
    """Defect: the protocol stayed "grasping" with no trial behind it; Stop did nothing and
    every grasp and patient change was refused until a restart."""
    calls: list[int] = []
    start = app.core.recorder.start_trial

    def start_trial(*a: object, **kw: object) -> object:
        _fail(calls, {1})
        return start(*a, **kw)

    monkeypatch.setattr(app.core.recorder, "start_trial", start_trial)
    handle(app, _protocol())
    p = app.state.protocol
    assert p.phase == "ended" and not app.state.grasping, (p, app.state.trial)
    assert "Ended before repetition 1" in p.words and "did not move" in p.words, p.words
    run = _stored_run(app, p.run_id)
    assert run.status == "stopped" and run.repetitions == (), run
    assert app.state.alarms, "the therapist is told"
    for alarm in app.state.alarms:
        handle(app, rq.AcknowledgeAlarm(client_id=-1, alarm_id=alarm.id))
    # The station takes a protocol again.
    handle(app, _protocol(repetitions=1))
    assert app.state.protocol.phase == "grasping", app.state.message
    _ended(app)
    assert _stored_run(app, app.state.protocol.run_id).status == "completed"


def test_an_end_the_database_refuses_is_shown_and_stored_later(app, monkeypatch):
    """Defect: `end_protocol_run` failing after the last repetition left the protocol
    "grasping" (Stop did nothing) and the run `running` in the store. The end now goes
    through the recorder: the protocol ends in the app at once, an alarm says the end is not
    saved yet, and it is written once the lock goes."""
    monkeypatch.setattr(protocols, "END_WAIT_S", 1.0)
    monkeypatch.setattr(trials_handler, "RECORD_WAIT_S", 1.0)
    handle(app, _protocol(repetitions=1))
    wait_until(lambda: app.state.trial.phase == "running", timeout_s=20, what="the grasp")
    run_id = app.state.protocol.run_id
    lock = sqlite3.connect(app.cfg.db_path, isolation_level=None)
    try:
        lock.execute("BEGIN IMMEDIATE")       # another program holds the write lock
        _ended(app)
        p = app.state.protocol
        assert not app.state.grasping and "1 of 1 repetitions done" in p.words, p.words
        wait_until(lambda: any("exercise protocol could not be saved" in a.message
                               for a in app.state.alarms), timeout_s=10,
                   what=f"the not-saved alarm ({[a.message for a in app.state.alarms]})")
        assert app.store.protocol_run(run_id).status == "running"   # not written yet
    finally:
        lock.execute("ROLLBACK")
        lock.close()
    wait_until(lambda: app.store.protocol_run(run_id).status == "completed", timeout_s=10,
               what="the end stored once the lock went")


def test_a_repetition_whose_record_fails_never_moves_the_glove(app, monkeypatch):
    """Defect: the glove started before its repetition was written; the write failing left
    the grasp running outside its protocol's record ("A grasp is already running")."""
    calls: list[int] = []
    add = app.core.store.add_repetition

    def add_repetition(*a: object, **kw: object) -> object:
        _fail(calls, {2})
        return add(*a, **kw)

    monkeypatch.setattr(app.core.store, "add_repetition", add_repetition)
    ran = _glove_trials(app)
    handle(app, _protocol())
    _ended(app)
    time.sleep(1.0)
    p = app.state.protocol
    assert len(ran) == 1 and app.state.trial.phase == "idle", (ran, app.state.trial)
    assert "Ended before repetition 2" in p.words and "already running" not in p.words, p.words
    run = _stored_run(app, p.run_id)
    assert run.status == "stopped" and [r.repetition for r in run.repetitions] == [1], run
    unrun = list(app.store.db.query(
        "SELECT t.id, t.status, t.stop_reason, (SELECT COUNT(*) FROM samples s"
        " WHERE s.trial_id = t.id) AS n FROM trials t WHERE t.id > ?",
        (run.repetitions[0].trial_id,)))
    assert [(u["status"], u["n"]) for u in unrun] == [("stopped", 0)], unrun
    assert "not run" in unrun[0]["stop_reason"], unrun


def test_stop_as_a_repetition_completes_counts_it_as_the_store_does(app):
    """Defect: the app said "1 of 3 done" while the store listed repetition 2 completed."""
    pressed: list[int] = []

    def stop_as_second_completes(item: object) -> None:
        if isinstance(item, TrialResult) and item.status == "completed" \
                and app.state.protocol.repetition == 2 and not pressed:
            pressed.append(item.trial)
            app.stop_alarms.stop_now("127.0.0.1", "button")

    assert app.glove_runner is not None
    app.glove_runner.add_listener(stop_as_second_completes)
    handle(app, _protocol(repetitions=3))
    _ended(app, timeout_s=60)
    p = app.state.protocol
    run = _stored_run(app, p.run_id)
    assert [(r.repetition, r.status) for r in run.repetitions] == [(1, "completed"),
                                                                   (2, "completed")], run
    assert p.done == run.completed == 2 and "2 of 3 repetitions done" in p.words, p.words
    assert "by the operator" in p.words and run.status == "stopped", (p.words, run)
    assert_plain_words(p.words)


def test_a_browser_leaving_during_a_rest_is_the_reason_given(app):
    """Defect: recorded as "Stopped by the operator during the rest"."""
    handle(app, _protocol(rest_s=20.0))
    wait_until(lambda: app.state.protocol.phase == "resting", timeout_s=30, what="a rest")
    app.core.set(controller=99)
    handle(app, rq.ClientLeft(client_id=99))
    _ended(app, timeout_s=5)
    run = _stored_run(app, app.state.protocol.run_id)
    assert run.status == "stopped", run
    assert "because the controlling browser disconnected" in (run.end_reason or ""), run
    assert "operator" not in (run.end_reason or ""), run.end_reason
    assert run.end_reason in app.state.protocol.words


def test_a_wall_clock_jump_does_not_cut_a_rest_short(app, monkeypatch):
    """Defect: rests were timed with time.time(); the clock set an hour ahead ended one."""
    handle(app, _protocol(rest_s=30.0))
    wait_until(lambda: app.state.protocol.phase == "resting", timeout_s=30, what="a rest")
    wall = time.time
    monkeypatch.setattr(time, "time", lambda: wall() + 3600.0)
    time.sleep(1.5)
    assert app.wait_idle()
    p = app.state.protocol
    monkeypatch.undo()
    assert p.phase == "resting" and 25 <= p.rest_left_s <= 29, p
    app.stop_alarms.stop_now("127.0.0.1", "button")
    _ended(app, timeout_s=5)
    assert "Stopped by the operator during the rest before repetition 2" in \
        app.state.protocol.words, app.state.protocol.words


def test_a_shutdown_during_a_rest_ends_the_run_as_stopped(tmp_path):
    """Defect: a clean `app.stop()` left the run `running`; reopened, it read `interrupted`
    ("crash or kill")."""
    app = _ready(tmp_path)
    try:
        handle(app, _protocol(rest_s=60.0))
        wait_until(lambda: app.state.protocol.phase == "resting", timeout_s=30, what="a rest")
        run_id = app.state.protocol.run_id
    finally:
        app.stop()
    store = SessionStore(tmp_path / "sessions.db")
    try:
        run = store.protocol_run(run_id)
    finally:
        store.close()
    assert run.status == "stopped", run
    assert run.end_reason == ("Stopped because the station was shut down during the rest "
                              "before repetition 2."), run.end_reason
