"""Glove tab, calibration: start, answer, cancel and save a guided procedure.

Owns the running `CalibrationSession` (app/calibration_session.py; its worker thread drives
the glove and posts `CalibrationProgress`) and whether its result was saved. While one runs
the glove is the calibration's: no grasp starts (Trials asks `running`).
"""

from __future__ import annotations

from app import requests as rq
from app import stored_calibrations
from app.calibration_session import CalibrationSession, CalibrationUpdate
from app.core import AppCore
from app.messages import CalibrationProgress
from app.view import ClientView
from glove.serial_device import SerialDevice


class CalibrationControl:
    def __init__(self, core: AppCore) -> None:
        self._core = core
        self.session: CalibrationSession | None = None
        self._saved = False

    @property
    def running(self) -> bool:
        return self.session is not None and not self.session.finished

    def close(self) -> None:
        """End the procedure (the glove is going away)."""
        if self.session is not None:
            self.session.close()
            self.session = None

    def on_action(self, req: rq.CalibrationAction) -> None:
        core = self._core
        if not core.needs_control(req):
            return
        cal = self.session
        if req.action == "start":
            self._start(req)
        elif cal is None:
            core.set(message="No calibration is running.")
        elif req.action == "next":
            cal.answer(req.value)
        elif req.action == "cancel":
            cal.cancel()
            core.log_event("operator_action", "calibration cancelled")
        elif req.action == "save":
            self._save(cal)

    def _start(self, req: rq.CalibrationAction) -> None:
        core = self._core
        device = core.hub.glove
        problem = None
        if device is None or not core.state.glove.connected:
            problem = "Connect the glove first."
        elif core.state.grasping:
            problem = "Wait for the grasp (or the exercise protocol) to end."
        elif self.running:
            problem = "A calibration is already running."
        if problem:
            core.set(message=problem)
            return
        self._saved = False
        self.session = CalibrationSession(
            req.procedure, req.target, device, core.state.glove.kind == "emulator",
            lambda u: core.submit(CalibrationProgress(u)), params=core.params)
        core.log_event("operator_action", f"calibration started: {req.procedure} {req.target}")

    def _save(self, cal: CalibrationSession) -> None:
        core = self._core
        g = core.state.glove
        rec = cal.proc.save(core.store, g.identity, core.cfg.operator, g.firmware)
        device = core.hub.glove
        if not isinstance(device, SerialDevice):
            raise RuntimeError("the glove was disconnected before its calibration was applied")
        stored_calibrations.apply(core.store, device, g.identity)
        self._saved = True
        core.log_event("operator_action", f"calibration saved and applied: {rec.kind} "
                                          f"v{rec.version} ({cal.proc.target})")
        # One status for every panel: the top bar and the Glove tab render it at once.
        core.set(calibration=stored_calibrations.status(core.store, g.identity),
                 message=f"Calibration saved and applied: "
                         f"{stored_calibrations.kind_words(rec.kind)}, version {rec.version}.")
        self.show()

    def on_progress(self, msg: CalibrationProgress) -> None:
        """Show the step the worker posted (and the result, once there is one)."""
        self.show(msg.update)

    def show_current(self, view: ClientView) -> None:
        """Bring one (new) browser's calibration panel up to the running procedure."""
        if self.session is not None:
            view.show_calibration(self.session.proc.state, None, "", self._saved)

    def show(self, update: CalibrationUpdate | None = None) -> None:
        """Show the procedure's state: `update`'s, or the procedure's own when None."""
        cal = self.session
        if cal is None:
            return
        state = update.state if update is not None else cal.proc.state
        result = update.result if update is not None else None
        if result is None:
            try:
                result = cal.proc.result()
            except ValueError:
                result = None
        error = update.error if update is not None else ""
        for v in self._core.views_snapshot():
            v.show_calibration(state, result, error, self._saved)
