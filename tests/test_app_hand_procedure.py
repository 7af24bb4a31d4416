"""The hand identification's control in the app (issue 19), without a browser: it needs the
patient chosen (the hand is theirs), and a run that ends without a result (here cancelled at
its set-up) is stored on the patient at once with its reason, never as the hand in use.
Real parts: the app's loop and handlers, the physics emulator behind a pseudo-terminal, the
session store in SQLite. (The whole procedure, in Chromium:
tests/test_app_hand_identification_browser.py.)"""

from __future__ import annotations

from app import requests as rq
from glove.calibration_hand import HAND_PROCEDURE
from glove.calibration_procedure import Phase
from tests.browser_util import wait_until
from tests.drill_util import handle, make_app

PATIENT = "P-0079"
TARGET = "all fingers and thumb"


def test_the_hand_procedure_needs_a_patient_and_keeps_a_cancelled_run(tmp_path):
    app = make_app(tmp_path, operator="dr-test")
    try:
        app.submit(rq.ConnectGlove(client_id=-1, port="emulator"))
        assert app.wait_idle(60.0)
        wait_until(lambda: app.state.glove.connected, timeout_s=60, what="emulator connected")
        start = rq.CalibrationAction(client_id=-1, action="start", procedure=HAND_PROCEDURE,
                                     target=TARGET)
        assert handle(app, start) == "Choose the patient first (Patient tab): the hand is theirs."
        assert app.calibration.session is None

        assert handle(app, rq.CreatePatient(client_id=-1, code=PATIENT)).endswith("created.")
        handle(app, start)
        session = app.calibration.session
        assert session is not None and session.proc.state.phase is Phase.SETUP
        handle(app, rq.CalibrationAction(client_id=-1, action="cancel"))
        wait_until(lambda: bool(app.store.hand_history(PATIENT)), timeout_s=20,
                   what="the cancelled run stored")
        assert app.wait_idle()
        (rec,) = app.store.hand_history(PATIENT)
        assert (rec.status, rec.active, rec.reason) == (
            "cancelled", False, "Cancelled by the operator.")
        assert rec.glove_identity == app.state.glove.identity and rec.operator == "dr-test"
        assert app.store.active_hand(PATIENT) is None
        assert app.state.message == (f"The hand identification was cancelled; kept on {PATIENT}'s "
                                     "record with why. Previews keep the hand they used.")
    finally:
        app.stop()


def _identification_measuring(tmp_path):
    app = make_app(tmp_path, operator="dr-test")
    app.submit(rq.ConnectGlove(client_id=-1, port="emulator"))
    assert app.wait_idle(60.0)
    wait_until(lambda: app.state.glove.connected, timeout_s=60, what="emulator connected")
    assert handle(app, rq.CreatePatient(client_id=-1, code=PATIENT)).endswith("created.")
    handle(app, rq.CalibrationAction(client_id=-1, action="start", procedure=HAND_PROCEDURE,
                                     target=TARGET))
    # The fingers rest straight (MCP, then PIP and DIP); then the set-up is confirmed. Each
    # answer waits for its step: one to a step that has passed is dropped.
    for value in (0.0, 0.0, None):
        step = app.calibration.session.proc.state.step_index
        handle(app, rq.CalibrationAction(client_id=-1, action="next", value=value))
        wait_until(lambda step=step: app.calibration.session.proc.state.step_index > step,
                   timeout_s=30, what="the next step")
    wait_until(lambda: app.calibration.session.proc.state.phase is Phase.MEASURING,
               timeout_s=30, what="the sweep measuring")
    return app


def test_the_patient_cannot_change_under_a_running_hand_identification(tmp_path):
    """The sweep took the patient's limits when it began: a change now would be stored but
    not applied to it (and an archived patient's fingers would still be pressed)."""
    app = _identification_measuring(tmp_path)
    try:
        said = handle(app, rq.UpdatePatientLimits(client_id=-1, force_limits=(1.0,) * 5
                                                  + (0.05,)))
        assert said.startswith("Wait for the calibration (or the hand identification) to end")
        assert app.store.get_patient(PATIENT).force_limit("index") != 1.0
        assert handle(app, rq.SelectPatient(client_id=-1, code=PATIENT)).startswith("Wait")
    finally:
        app.stop()


def test_the_browser_in_control_leaving_stops_a_hand_identification(tmp_path):
    """The glove never moves unattended: a sweep pressing the patient's fingers stops, and the
    glove opens, when the browser in control goes away (as a grasp did already)."""
    app = _identification_measuring(tmp_path)
    try:
        app.core.set(controller=7)                  # browser 7 is in control, and leaves
        handle(app, rq.ClientLeft(client_id=7))
        wait_until(lambda: app.calibration.session.proc.state.finished, timeout_s=10,
                   what="the sweep stopped")
        assert app.calibration.session.proc.state.phase is Phase.CANCELLED
        assert app.state.controller is None
    finally:
        app.stop()

