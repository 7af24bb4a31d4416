"""Glove tab, calibration: start, answer, cancel and save a guided procedure.

Owns the running `CalibrationSession` (app/calibration_session.py; its worker thread drives
the glove and posts `CalibrationProgress`) and whether its result was saved. While one runs
the glove is the calibration's: no grasp starts (Trials asks `running`).

The patient's hand identification runs here too: on the patient chosen when it starts,
within that patient's force limits; "save" stores it on the patient's record (the hand the
patient's previews then use), and a run that failed or was cancelled is stored at once with
its reason (it never becomes the hand in use).
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from app import requests as rq
from app import stored_calibrations
from app.calibration_session import CalibrationSession, CalibrationUpdate, HandSetup
from app.core import AppCore
from app.messages import CalibrationProgress
from app.sign_in import ENGINEER_PROCEDURES
from app.view import ClientView
from app.words import day_words, stiffness_words
from glove.calibration_hand import HAND_PROCEDURE, HandProcedure
from glove.calibration_procedure import CalibrationProcedure, Phase
from glove.device import ACTUATORS, DeviceError, DeviceRefusedError
from glove.serial_device import SerialDevice
from sessions.errors import SessionStoreError

log = logging.getLogger(__name__)

NOT_SAVED_IMPLAUSIBLE = (
    "Not saved: the glove refuses this table, which lies too far from its motor's own "
    "force for its current (a fit gone wrong, or a load cell or weights not set up as the "
    "steps say). The calibration in use is unchanged; check the set-up and calibrate again.")


class CalibrationControl:
    def __init__(self, core: AppCore) -> None:
        self._core = core
        self.session: CalibrationSession | None = None
        self._saved = False
        self._hand_patient: str | None = None   # the patient a hand identification is for
        self.on_hand_stored: Callable[[], None] = lambda: None
        """Called once a hand identification is stored (the Patient view shows it)."""

    @property
    def running(self) -> bool:
        return self.session is not None and not self.session.finished

    def close(self) -> None:
        """End the procedure (the glove is going away)."""
        if self.session is not None:
            self.session.close()
            self.session = None

    def permitted(self, req: rq.CalibrationAction, view: ClientView) -> bool:
        """Whether the browser's operator may do this: a glove calibration is an engineer's
        (app/sign_in.py); cancelling is anyone's. A refusal is told and logged."""
        procedure = (req.procedure if req.action == "start"
                     else self.session.procedure if self.session is not None else "")
        if req.action == "cancel" or procedure not in ENGINEER_PROCEDURES or view.engineer:
            return True
        who = view.operator.name if view.operator is not None else "?"
        view.notify("Engineers only", "Calibrating the glove is for engineers: ask one to "
                                      "sign in.", color="orange")
        self._core.log_security("role_refused", self._core.guard.peer_of(req.client_id),
                                f"browser {req.client_id}: {who} (therapist) asked to "
                                f"{req.action} the {procedure} calibration")
        return False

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
            core.log_event("operator_action", "calibration cancelled",
                           about=None if isinstance(cal.proc, HandProcedure) else "glove")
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
        elif req.procedure == HAND_PROCEDURE and core.state.patient is None:
            problem = "Choose the patient first (Patient tab): the hand is theirs."
        elif (req.procedure == HAND_PROCEDURE and core.state.patient is not None
              and core.store.get_patient(core.state.patient).archived):
            problem = f"{core.state.patient} is archived: restore the patient first."
        if problem:
            core.set(message=problem)
            return
        self._saved = False
        hand = None
        self._hand_patient = None
        if req.procedure == HAND_PROCEDURE:
            assert core.state.patient is not None
            p = core.store.get_patient(core.state.patient)
            emulator = core.hub.emulator
            hand = HandSetup(tuple(p.force_limit(a) for a in ACTUATORS),
                             emulator.clear if emulator is not None else None)
            self._hand_patient = p.code
        self.session = CalibrationSession(
            req.procedure, req.target, device, core.state.glove.kind == "emulator",
            lambda u: core.submit(CalibrationProgress(u)), params=core.params, hand=hand)
        # A glove's calibration is the glove's; a hand identification is the patient's.
        core.log_event("operator_action", f"calibration started: {req.procedure} {req.target}",
                       about=None if req.procedure == HAND_PROCEDURE else "glove")

    def _save(self, cal: CalibrationSession) -> None:
        if isinstance(cal.proc, HandProcedure):
            if cal.proc.state.phase is Phase.DONE and not self._saved:
                self._store_hand(cal.proc)
            return
        core = self._core
        g = core.state.glove
        assert isinstance(cal.proc, CalibrationProcedure)
        device = core.hub.glove
        problem = ("Already saved." if self._saved else
                   "Wait for the grasp to end before saving: the glove takes no new table "
                   "while it moves." if core.state.grasping else
                   "Not saved: the glove was disconnected." if not isinstance(
                       device, SerialDevice) else None)
        if problem:
            core.set(message=problem)
            self.show(note=problem)
            return
        assert isinstance(device, SerialDevice)
        # The glove takes the new table first: the store names a version active only once
        # the glove holds it (read back), so the record never says what the glove does not.
        try:
            cal.proc.apply(device)
        except DeviceError as exc:
            log.warning("the glove refused the new %s table: %s", cal.proc.target, exc)
            try:
                stored_calibrations.apply(core.store, device, g.identity)   # the old ones back
            except DeviceError:
                log.exception("the glove's stored tables could not be sent again")
            said = (NOT_SAVED_IMPLAUSIBLE if isinstance(exc, DeviceRefusedError)
                    and exc.status == "BAD_VALUE" else
                    f"Not saved: the glove did not take the new table ({exc}). The "
                    "calibration in use is unchanged; try Save again.")
            core.set(message=said)
            self.show(note=said)
            return
        rec = cal.proc.save(core.store, g.identity, core.actor(), g.firmware)
        self._saved = True
        try:
            stored_calibrations.apply(core.store, device, g.identity)   # shared tables too
        except DeviceError as exc:
            core.raise_alarm(f"Calibration saved as version {rec.version}, but the glove did "
                             "not take every table: disconnect and connect the glove to send "
                             "them again.", detail=repr(exc), about="glove")
            return
        core.log_event("operator_action", f"calibration saved and applied: {rec.kind} "
                                          f"v{rec.version} ({cal.proc.target})",
                       about="glove")
        # One status for every panel: the top bar and the Glove tab render it at once.
        core.set(calibration=stored_calibrations.status(core.store, g.identity),
                 message=f"Calibration saved and applied: "
                         f"{stored_calibrations.kind_words(rec.kind)}, version {rec.version}.")
        self.show()

    def _store_hand(self, proc: HandProcedure) -> None:
        """Store the identification on the patient it was started for: identified, as the
        hand the patient's previews use; failed or cancelled, with its reason."""
        core = self._core
        code = self._hand_patient
        assert code is not None
        g = core.state.glove
        ident = proc.result()
        try:
            core.store.register_glove(g.identity, g.firmware or None)
            rec = core.store.add_hand_identification(code, g.identity, ident,
                                                     operator=core.actor())
        except SessionStoreError as exc:
            log.exception("could not store the hand identification of %s", code)
            core.set(message=f"The hand identification was not stored: {exc}")
            return
        self._saved = True
        core.log_event("operator_action", f"hand identification stored: {rec.status} "
                                          f"v{rec.version} ({code})")
        if rec.status == "identified":
            mcp = rec.profile["mcp_stiffness_nm_per_rad"]
            words = (f"{code}'s hand saved ({stiffness_words(mcp)}: MCP {mcp:.2f} N·m/rad, "
                     f"{day_words(rec.created_at)}): previews now use it.")
        else:
            how = "was cancelled" if rec.status == "cancelled" else "failed"
            words = (f"The hand identification {how}; kept on {code}'s record with why. "
                     "Previews keep the hand they used.")
        core.set(message=words)
        self.on_hand_stored()
        self.show()

    def on_progress(self, msg: CalibrationProgress) -> None:
        """Show the step the worker posted (and the result, once there is one). A hand
        identification that failed or was cancelled is stored at once, with why."""
        cal = self.session
        state = msg.update.state
        if (cal is not None and isinstance(cal.proc, HandProcedure) and not self._saved
                and getattr(state, "phase", None) in (Phase.FAILED, Phase.CANCELLED)):
            try:
                cal.proc.result()
            except ValueError:
                pass
            else:
                self._store_hand(cal.proc)
        self.show(msg.update)

    def show_current(self, view: ClientView) -> None:
        """Bring one (new) browser's calibration panel up to the running procedure."""
        if self.session is not None:
            view.show_calibration(self.session.proc.state, None, "", self._saved)

    def show(self, update: CalibrationUpdate | None = None, note: str = "") -> None:
        """Show the procedure's state: `update`'s, or the procedure's own when None (with
        `note` beside it: why a Save was not taken, say, where the Save button is)."""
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
        error = update.error if update is not None else note
        for v in self._core.views_snapshot():
            v.show_calibration(state, result, error, self._saved)
