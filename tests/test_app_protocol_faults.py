"""Exercise protocols when things go wrong (app/handlers/protocols.py), on the emulated glove
and a real SQLite file: Stop as a repetition completes counts it as the store does; a browser
leaving, and the shutdown, are named as the end's reason; a wall-clock jump does not cut a
rest short.

One app serves the module (each app takes seconds to start); every test leaves it with no
protocol under way and no alarm."""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from app import requests as rq
from app.app import ExoGloveApp
from policy.runner import TrialResult
from sessions.store import SessionStore
from tests.browser_util import assert_plain_words, wait_until
from tests.drill_util import connect_glove, handle, make_app, prepare_patient_and_calibration

pytestmark = pytest.mark.slow

HOLD_S, REST_S = 3.0, 1.5


def _protocol(**kw: object) -> rq.StartProtocol:
    base: dict[str, object] = {"client_id": -1, "grasp": "cylinder", "object_name": "glue_jar",
                               "repetitions": 2, "sets": 1, "hold_s": HOLD_S,
                               "rest_s": REST_S, "rest_between_sets_s": 30.0,
                               "confirmed": True}
    base.update(kw)
    return rq.StartProtocol(**base)  # type: ignore[arg-type]


def _ready(tmp: Path) -> ExoGloveApp:
    app = make_app(tmp, operator="dr-faults")
    prepare_patient_and_calibration(app)
    connect_glove(app, "emulator")
    return app


@pytest.fixture(scope="module")
def app(tmp_path_factory: pytest.TempPathFactory) -> Iterator[ExoGloveApp]:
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


def _ended(app: ExoGloveApp, timeout_s: float = 40.0) -> None:
    wait_until(lambda: app.state.protocol.phase == "ended", timeout_s=timeout_s,
               what=f"protocol ended ({app.state.protocol})")
    assert app.wait_idle()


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
    run = app.store.protocol_run(p.run_id)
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
    run = app.store.protocol_run(app.state.protocol.run_id)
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
