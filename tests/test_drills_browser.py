"""Drill: the browser in control disconnects mid-trial. Documented rule (README, safety
case): a grasp never runs unattended, so the trial stops and the glove opens; a browser that
only watches may come and go without effect. Real Chromium."""

from __future__ import annotations

import pytest

from app import requests as rq
from tests.browser_util import open_app, wait_until
from tests.drill_util import PATIENT, make_app

pytestmark = pytest.mark.browser


@pytest.fixture()
def app(tmp_path):
    a = make_app(tmp_path, trial_duration_s=30.0)
    yield a
    a.stop()


def test_controlling_browser_disconnect_stops_the_trial(app, chromium, artifacts_dir):
    controller = open_app(chromium, app.port)
    wait_until(lambda: len(app.views) == 1 and app.state.controller is not None,
               what="the browser holds control")
    control_id = app.state.controller
    app.submit(rq.CreatePatient(client_id=-1, code=PATIENT))
    assert app.wait_idle()
    assert app.state.patient == PATIENT

    controller.get_by_role("tab", name="Grasp").click()
    preview = controller.get_by_role("button", name="Preview in simulation").first
    wait_until(preview.is_enabled, timeout_s=20, what="Preview enabled in the browser")
    preview.click()
    wait_until(lambda: app.state.trial.phase == "running", what="preview running")
    trial_id = app.state.trial.trial_id
    controller.screenshot(path=str(artifacts_dir / "drill_browser_running.png"))

    app.submit(rq.ClientLeft(client_id=control_id + 1000))   # a watcher leaving ...
    assert app.wait_idle()                                     # ... changes nothing
    assert app.state.trial.phase == "running" and app.state.controller == control_id

    controller.close()                  # the browser in control goes away mid-grasp
    wait_until(lambda: app.state.trial.phase == "idle" and app.state.result is not None,
               timeout_s=15, what="trial stopped")
    assert app.wait_idle()
    assert app.state.result.status == "stopped"
    assert app.state.controller is None
    assert app.store.get_trial(trial_id).status == "stopped"
    details = [e.detail for e in app.store.events(session_id=app.state.session_id)
               if e.kind == "operator_action"]
    assert any("disconnected" in d for d in details), details
