"""Connecting the glove: the stored calibration is sent to it, and where that fails, the app
says so and runs no grasp on it (real parts: the app's loop, the physics emulator behind a
pseudo-terminal, SQLite)."""

from __future__ import annotations

from app import requests as rq
from glove.device import DeviceError
from glove.serial_device import SerialDevice
from tests.browser_util import wait_until
from tests.drill_util import handle, make_app, prepare_patient_and_calibration


def test_a_glove_that_did_not_get_its_stored_calibration_runs_no_grasp(tmp_path, monkeypatch):
    """On connect the stored tables are sent; if that fails the app raised an alarm but still
    said the glove was calibrated, and let grasps run on tables the glove never received."""
    def refuse(self, *_args, **_kw):
        raise DeviceError("table upload timed out")

    app = make_app(tmp_path, operator="dr-test")
    try:
        prepare_patient_and_calibration(app)
        monkeypatch.setattr(SerialDevice, "upload_table", refuse)
        app.submit(rq.ConnectGlove(client_id=-1, port="emulator"))
        assert app.wait_idle(60.0)
        wait_until(lambda: app.state.glove.connected, timeout_s=60, what="emulator connected")
        assert [a.message for a in app.state.alarms] == [
            "The stored calibration could not be sent to the glove: table upload timed out"]
        assert not app.state.calibration.valid
        handle(app, rq.AcknowledgeAlarm(client_id=-1, alarm_id=app.state.alarms[0].id))
        said = handle(app, rq.RunOnGlove(client_id=-1, grasp="cylinder",
                                         object_name="glue_jar", confirmed=True))
        assert said.startswith("The glove is not calibrated for grasps yet: still needed: the "
                               "stored calibration sent to the glove"), said
        assert app.state.trial.phase == "idle"
    finally:
        app.stop()
