"""Patient tab and sessions: create, select, change and archive a patient; open a session
for the patient on the device a grasp runs on, and close it when either changes.

`Sessions` owns which session is open (for which patient, on which device); `Patients`
handles the patient requests and keeps the runners' limits in step with the patient's.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from app import requests as rq
from app.core import AppCore
from app.handlers.calibration import CalibrationControl
from app.handlers.review import Review
from app.patient_limits import limit_problems, new_patient_limits
from app.runners import Runners
from app.state import Source
from app.view import ClientView
from app.words import day_words, hand_summary_words, objects_beyond_glove_words
from glove.device import ACTUATORS, ROTARY
from sessions.errors import SessionStoreError
from sessions.store import SessionStore
from sim.model import PatientProfile

log = logging.getLogger(__name__)


class Sessions:
    def __init__(self, core: AppCore) -> None:
        self._core = core
        # (patient, device kind, device identity) of the open one
        self._key: tuple[str, str, str] | None = None

    def ensure(self, source: Source) -> int:
        """The open session for the current patient on `source`'s device, opened if needed."""
        core = self._core
        if core.state.patient is None:
            raise ValueError("choose a patient first")
        kind = "sim" if source == "sim" else core.state.glove.kind
        info = core.hub.sim_info() if source == "sim" else core.hub.glove_info()
        # A second glove (another identity, same kind) gets its own session.
        key = (core.state.patient, kind, info.identity)
        if core.state.session_id is not None and self._key == key:
            return core.state.session_id
        self.end()
        core.store.register_glove(info.identity, info.firmware_version)
        session = core.store.start_session(core.state.patient, info.identity,
                                           operator=core.actor(),
                                           device_kind=kind if kind != "none" else "sim")
        self._key = key
        core.set(session_id=session.id, session_on=(source, info.identity))
        return session.id

    def end(self) -> None:
        """Close the open session (its samples flushed first), if any."""
        core = self._core
        sid = core.state.session_id
        if sid is not None:
            try:
                core.recorder.flush()
                core.store.end_session(sid)
            except SessionStoreError:
                log.exception("could not end session %s", sid)
            core.state = core.state.with_(session_id=None, session_on=None)


class Patients:
    def __init__(self, core: AppCore, runners: Runners, sessions: Sessions,
                 review: Review, calibration: CalibrationControl) -> None:
        self._core = core
        self._runners = runners
        self._sessions = sessions
        self._review = review
        self._calibration = calibration

    def _busy(self, doing: str) -> str | None:
        """Why the patient (their limits, record or choice) may not change now: a grasp or
        protocol runs, or a calibration does (a hand identification took the patient's
        limits when it began and presses their fingers); None if it may."""
        if self._core.state.grasping:
            return f"Wait for the grasp (or the exercise protocol) to end before {doing}."
        if self._calibration.running:
            return (f"Wait for the calibration (or the hand identification) to end, or "
                    f"press Stop, before {doing}.")
        return None

    def on_create(self, req: rq.CreatePatient) -> None:
        core = self._core
        if not core.needs_control(req):
            return
        busy = self._busy("creating a patient")   # creating selects the new patient
        if busy:
            core.set(message=busy)
            return
        # A new patient gets the new-patient limits unless the therapist typed others, and a
        # typed limit out of range is refused by name, never changed (app/patient_limits.py).
        typed = req.force_limits or new_patient_limits(core.params)
        problems = limit_problems(typed, core.params)
        if problems:
            core.set(message="Patient not created: " + "; ".join(problems) + ".")
            return
        limits = dict(zip(ACTUATORS, typed, strict=True))
        try:
            core.store.create_patient(req.code, req.hand_side, notes=req.notes,
                                      force_limits=limits)
        except SessionStoreError as exc:
            core.set(message=f"Patient not created: {exc}")
            return
        self._select(req.code)
        core.set(message=f"Patient {req.code} created.")

    def on_select(self, req: rq.SelectPatient) -> None:
        core = self._core
        if not core.needs_control(req):
            return
        busy = self._busy("changing patient")
        if busy:
            core.set(message=busy)
            return
        try:
            core.store.get_patient(req.code)
        except SessionStoreError as exc:
            core.set(message=f"No such patient: {exc}")
            return
        self._select(req.code)

    def _patient_to_change(self, req: rq.Request, no_patient: str, doing: str) -> str | None:
        """The current patient, if `req` may change them now: from the browser in control,
        with a patient chosen, never while a grasp or a protocol runs (else says why)."""
        core = self._core
        if not core.needs_control(req):
            return None
        if core.state.patient is None:
            core.set(message=no_patient)
            return None
        busy = self._busy(doing)
        if busy:
            core.set(message=busy)
            return None
        return core.state.patient

    def on_update_limits(self, req: rq.UpdatePatientLimits) -> None:
        """Change the current patient's force limits (all six, or none: () keeps them) and
        notes; the store keeps each change with the operator's name, the runners get the
        new limits at once. Refused while a grasp runs, like a change of patient."""
        core = self._core
        code = self._patient_to_change(req, "Choose or create a patient first.",
                                       "changing limits")
        if code is None:
            return
        problems = limit_problems(req.force_limits, core.params) if req.force_limits else []
        if problems:
            core.set(message="Limits not changed: " + "; ".join(problems) + ".")
            return
        try:
            core.store.update_patient(code, changed_by=core.actor(req.client_id),
                                      notes=req.notes,
                                      force_limits=req.force_limits or None)
        except SessionStoreError as exc:
            core.set(message=f"Limits not changed: {exc}")
            return
        self._runners.limits_changed()
        self.refresh()
        core.set(message=f"Changes to {code} saved.")

    def on_archive(self, req: rq.ArchivePatient) -> None:
        """Archive the current patient or restore them; kept with the operator's name."""
        core = self._core
        code = self._patient_to_change(req, "Choose a patient first.",
                                       "archiving or restoring a patient")
        if code is None:
            return
        try:
            core.store.set_archived(code, req.archived, changed_by=core.actor(req.client_id))
        except SessionStoreError as exc:
            core.set(message=f"Patient not changed: {exc}")
            return
        self._sessions.end()
        self.refresh()
        core.set(message=(f"{code} archived: every record is kept, the patient no longer "
                          "shows in the list, and no grasp runs until restored."
                          if req.archived else f"{code} restored."))

    def on_list(self, req: rq.ListPatients) -> None:
        view = self._core.views.get(req.client_id)
        if view is not None:
            self.refresh([view])

    def _select(self, code: str) -> None:
        self._sessions.end()
        # The last grasp's result (and its verdict form) belongs to the last patient.
        self._core.set(patient=code, session_id=None, session_on=None, result=None,
                       result_source=None, result_hand="")
        self._runners.limits_changed()
        self.refresh()
        self._review.refresh()

    def refresh(self, views: list[ClientView] | None = None) -> None:
        """Show the patient list and the current patient's summary."""
        core = self._core
        patients = core.store.list_patients()
        current = next((p for p in patients if p.code == core.state.patient), None)
        summary = (patient_summary(core.store, current.code, core.hub.objects_beyond_glove)
                   if current else "")
        for v in views or core.views_snapshot():
            v.show_patients(patients, current, summary)


BeyondGlove = Callable[[PatientProfile], tuple[str, ...]]
"""The objects a hand is too stiff for the glove to hold (`DeviceHub.objects_beyond_glove`)."""


def patient_summary(store: SessionStore, code: str, beyond_glove: BeyondGlove | None = None
                    ) -> str:
    """The Patient view's summary of a patient: hand side, force limits, the identified hand
    the previews use (or that they use the default one), the objects that hand is too stiff
    for (with `beyond_glove`), notes."""
    p = store.get_patient(code)
    lim = ", ".join(
        f"{'thumb base' if a == 'thumb_cmc' else a} {p.force_limit(a):g} "
        f"{'N·m' if i == ROTARY else 'N'}" for i, a in enumerate(ACTUATORS))
    try:
        record = store.active_hand(p.code)
        hand = hand_summary_words(record)
        if beyond_glove is not None:
            patient_hand = (PatientProfile(**record.profile) if record is not None
                            else PatientProfile())
            words = objects_beyond_glove_words(
                beyond_glove(patient_hand),
                (patient_hand.finger_mcp_rest_rad, patient_hand.finger_ip_rest_rad))
            hand += f"  \n{words}" if words else ""
    except SessionStoreError:
        log.exception("could not read the hand of %s", p.code)
        hand = "Hand: could not be read; previews use the default hand."
    archived = (f"**Archived** {day_words(p.archived_at)}: every record is kept; restore the "
                "patient (Change this patient) to run a grasp.  \n" if p.archived_at else "")
    return (f"**{p.code}** ({p.hand_side} hand). {archived}Force limits: {lim}.  \n"
            f"{hand}  \nNotes: {p.notes or '—'}")
