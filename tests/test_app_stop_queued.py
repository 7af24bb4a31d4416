"""Stop sticks: a start that was still waiting in the app's queue when Stop was pressed does
not run after it. Stop skips the queue (app/stop_bar.py), so before this a Preview pressed
just before Stop, on a busy station, ran its whole grasp while the screen said "Stopping"."""

from __future__ import annotations

import threading
import time

import pytest

from app import requests as rq
from tests.browser_util import wait_until
from tests.drill_util import handle, make_app


class _Busy:
    """Holds the app's loop (as a slow store write or rendering would) until released."""


@pytest.fixture
def app(tmp_path):
    a = make_app(tmp_path, operator="dr-stop", realtime=True)
    assert handle(a, rq.CreatePatient(client_id=-1, code="P-0701")) == "Patient P-0701 created."
    yield a
    a.stop()


def _hold_loop(app) -> threading.Event:
    gate = threading.Event()
    app.dispatch[_Busy] = lambda _item: gate.wait(10.0)
    app.submit(_Busy())
    return gate


def _trials(app) -> list[dict]:
    return list(app.store.db.query("SELECT id, status FROM trials ORDER BY id"))


def test_a_preview_waiting_in_the_queue_does_not_start_after_stop(app):
    gate = _hold_loop(app)
    app.submit(rq.Preview(client_id=-1, grasp="cylinder", object_name="glue_jar"))
    time.sleep(0.05)
    app.stop_alarms.stop_now("127.0.0.1", "button")
    gate.set()
    assert app.wait_idle(20.0)
    assert app.state.trial.phase == "idle"
    assert not app.runners.sim.busy and app.runners.sim.counters.periods == 0
    assert _trials(app) == []
    # Said, and not overwritten: the Stop's own request finds nothing running.
    assert app.state.message == "Not started: Stop was pressed after it was asked for."


def test_a_preview_asked_for_after_the_stop_runs(app):
    app.stop_alarms.stop_now("127.0.0.1", "button")
    assert app.wait_idle(20.0)
    handle(app, rq.Preview(client_id=-1, grasp="cylinder", object_name="glue_jar"))
    wait_until(lambda: app.runners.sim.counters.periods > 0, timeout_s=30,
               what="the preview running")
    app.stop_alarms.stop_now("127.0.0.1", "button")
    wait_until(lambda: app.state.trial.phase == "idle", timeout_s=30, what="the preview ended")
    assert [t["status"] for t in _trials(app)] == ["stopped"]


def test_a_stop_between_the_checks_and_the_runner_still_stops_the_trial(app):
    """Stop lands after the start was checked but before the runner had it (whose taking a
    request clears an earlier stop): the trial starts and stops at once."""
    runner = app.runners.sim
    take = runner.request_trial

    def stop_then_take(request):
        app.stop_alarms.stop_now("127.0.0.1", "button")
        take(request)

    runner.request_trial = stop_then_take
    handle(app, rq.Preview(client_id=-1, grasp="cylinder", object_name="glue_jar"))
    wait_until(lambda: app.state.trial.phase == "idle" and not runner.busy, timeout_s=30,
               what="the trial ended")
    assert [t["status"] for t in _trials(app)] == ["stopped"]
    assert runner.counters.periods <= 1


