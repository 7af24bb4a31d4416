"""The session store's session, trial and event queries: a patient's session on a glove
with the calibrations it used, its trials (results written by `sessions.db.finish_trial`),
and its events (safety stops, faults, operator actions) with their acknowledgement."""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

from glove.device import DeviceKind
from glove.grasps import GRASP_TYPES
from sessions import validate as v
from sessions.db import (
    check_event,
    check_trial_result,
    finish_trial,
    insert_event,
    insert_row,
    utc_now,
    write_txn,
)
from sessions.errors import SessionStoreError
from sessions.records import Calibration, Event, Session, Trial, TrialVerdict
from sessions.schema import DEVICE_KINDS, VERDICT_OUTCOMES
from sessions.store_base import StoreBase, locked


class SessionQueries(StoreBase):
    """Sessions, trials and events."""

    @locked
    def start_session(self, patient_code: str, glove_identity: str, *, operator: str,
                      device_kind: DeviceKind, calibration_ids: Sequence[int] | None = None,
                      notes: str = "") -> Session:
        """Open a session of a patient on a glove. The calibrations it uses are recorded:
        the given ids (which must belong to the glove), or else the glove's active ones."""
        patient = self._get_patient(patient_code)
        glove = self._get_glove(glove_identity)
        operator = v.text("operator", operator)
        kind = v.choice("device_kind", device_kind, DEVICE_KINDS)
        notes_or_null = v.text("notes", notes, max_len=v.MAX_NOTES_LEN, required=False) or None
        if calibration_ids is None:
            cal_ids = [r["id"] for r in self.db.query(
                "SELECT id FROM calibrations WHERE glove_id = ? AND active = 1", (glove.id,))]
        else:
            cal_ids = [v.record_id("calibration id", c) for c in calibration_ids]
            for c in cal_ids:
                if self._get_calibration(c).glove_id != glove.id:
                    raise v.fail("calibration id", f"{c} belongs to another glove")
        with write_txn(self.db):
            session_id = insert_row(self.db, "sessions", {
                "patient_id": patient.id, "glove_id": glove.id, "operator": operator,
                "device_kind": kind, "firmware_version": glove.firmware_version,
                "notes": notes_or_null, "started_at": utc_now()})
            self.db.table("session_calibrations").insert_all(
                {"session_id": session_id, "calibration_id": c} for c in cal_ids)
        return self._get_session(session_id)

    @locked
    def get_session(self, session_id: int) -> Session:
        return self._get_session(session_id)

    @locked
    def end_session(self, session_id: int) -> Session:
        """Close a session. Trials still running in it must be ended first (wait for
        `Recorder.end_trial(...).result()`)."""
        session = self._get_session(session_id)
        if session.ended_at is not None:
            raise SessionStoreError(f"session {session.id}: already ended")
        with write_txn(self.db):
            running = next(self.db.query("SELECT COUNT(*) AS n FROM trials WHERE session_id = ?"
                                         " AND status = 'running'", (session.id,)))["n"]
            if running:
                raise SessionStoreError(f"session {session.id}: {running} trial(s) still running;"
                                        " end them first")
            self.db.execute("UPDATE sessions SET ended_at = ?, end_reason = 'completed'"
                            " WHERE id = ?", (utc_now(), session.id))
        return self._get_session(session.id)

    @locked
    def session_calibrations(self, session_id: int) -> list[Calibration]:
        session = self._get_session(session_id)
        return [Calibration.from_row(r) for r in self.db.query(
            "SELECT c.* FROM calibrations c JOIN session_calibrations sc"
            " ON sc.calibration_id = c.id WHERE sc.session_id = ? ORDER BY c.kind", (session.id,))]

    @locked
    def start_trial(self, session_id: int, grasp_type: str, object_name: str, *,
                    policy_name: str, policy_version: str, seed: int | None = None,
                    hand_id: int | None = None, operator: str | None = None) -> Trial:
        """Open a trial (status running) in an open session; samples then go to
        `Recorder.record(trial.id, obs)` and the trial ends with `Recorder.end_trial`.
        hand_id: the session patient's identified hand the simulation runs on (None: the
        default hand, or the glove, on the patient's own hand). operator: who runs it
        (None: the session's operator)."""
        session = self._get_session(session_id)
        if session.ended_at is not None:
            raise SessionStoreError(f"session {session.id}: already ended")
        if hand_id is not None:
            hand = self._get_hand_row(v.record_id("hand_id", hand_id))
            if hand["patient_id"] != session.patient_id or hand["status"] != "identified":
                raise v.fail("hand_id", f"{hand_id} is no identified hand of this session's "
                                        "patient")
        row = {"session_id": session.id,
               "grasp_type": v.choice("grasp_type", grasp_type, GRASP_TYPES),
               "object_name": v.text("object_name", object_name),
               "policy_name": v.text("policy_name", policy_name),
               "policy_version": v.text("policy_version", policy_version),
               "seed": None if seed is None else v.integer("seed", seed),
               "status": "running", "started_at": utc_now(), "hand_id": hand_id,
               "operator": session.operator if operator is None
               else v.text("operator", operator)}
        with write_txn(self.db):
            trial_id = insert_row(self.db, "trials", row)
        return self._get_trial(trial_id)

    @locked
    def get_trial(self, trial_id: int) -> Trial:
        return self._get_trial(trial_id)

    @locked
    def end_trial(self, trial_id: int, *, status: str, success: bool | None = None,
                  peak_force_n: float | None = None, peak_torque_nm: float | None = None,
                  slip_m: float | None = None, duration_s: float | None = None,
                  stop_reason: str = "") -> Trial:
        """Close a trial without a recorder (a recorder's `end_trial` flushes its samples
        first, then calls this logic on its own connection)."""
        result = check_trial_result(status=status, success=success, peak_force_n=peak_force_n,
                                    peak_torque_nm=peak_torque_nm, slip_m=slip_m,
                                    duration_s=duration_s, stop_reason=stop_reason)
        trial_id = v.record_id("trial id", trial_id)
        with write_txn(self.db):
            finish_trial(self.db, trial_id, **result)
        return self._get_trial(trial_id)

    @locked
    def record_verdict(self, trial_id: int, outcome: str, *, judged_by: str,
                       pain: int | None = None, fatigue: int | None = None,
                       note: str = "") -> TrialVerdict:
        """Store the therapist's verdict on an ended trial (replacing an earlier one):
        outcome held / partly / dropped, pain and fatigue 0-10 or None, a note."""
        trial = self._get_trial(trial_id)
        if trial.status == "running":
            raise v.fail("trial", f"trial {trial.id} is still running: judge it once it ends")
        verdict = TrialVerdict(
            trial.id, v.choice("outcome", outcome, VERDICT_OUTCOMES), _score("pain", pain),
            _score("fatigue", fatigue),
            v.text("note", note, max_len=v.MAX_NOTES_LEN, required=False) or None,
            v.text("judged_by", judged_by), utc_now())
        with write_txn(self.db):
            self.db.table("trial_verdicts").insert(dataclasses.asdict(verdict), replace=True)
        return verdict

    @locked
    def verdict(self, trial_id: int) -> TrialVerdict | None:
        rows = list(self.db.query("SELECT * FROM trial_verdicts WHERE trial_id = ?",
                                  (v.record_id("trial id", trial_id),)))
        return TrialVerdict.from_row(rows[0]) if rows else None

    @locked
    def log_event(self, session_id: int | None, kind: str, detail: str = "", *,
                  trial_id: int | None = None, t_s: float | None = None,
                  faults: int | None = None, operator: str | None = None) -> Event:
        """Record a safety stop, fault, operator action, lost link or note; `operator`: who
        was signed in and in control; session_id None: the station's own event, outside any
        session (`station_events`). From the control thread, use `Recorder.log_event`,
        which never blocks."""
        args = check_event(session_id, kind, detail, trial_id=trial_id, t_s=t_s, faults=faults,
                           operator=operator)
        if args[0] is not None:
            self._get_session(args[0])
        if args[0] is not None and args[3]["trial_id"] is not None:
            if self._get_trial(args[3]["trial_id"]).session_id != args[0]:
                raise v.fail("trial id", f"{args[3]['trial_id']} is not in session {args[0]}")
        with write_txn(self.db):
            event_id = insert_event(self.db, *args[:3], **args[3])
        return self._get_event(event_id)

    @locked
    def acknowledge_event(self, event_id: int, by: str) -> Event:
        """A reviewer marks an event as seen."""
        event = self._get_event(event_id)
        with write_txn(self.db):
            self.db.execute("UPDATE events SET acknowledged = 1, acknowledged_by = ?,"
                            " acknowledged_at = ? WHERE id = ?",
                            (v.text("acknowledged_by", by), utc_now(), event.id))
        return self._get_event(event.id)

    @locked
    def station_events(self) -> list[Event]:
        """The station's own events, outside any session, oldest first."""
        return [Event.from_row(r) for r in self.db.query(
            "SELECT * FROM events WHERE session_id IS NULL ORDER BY id")]

    @locked
    def events(self, *, session_id: int | None = None, trial_id: int | None = None,
               unacknowledged_only: bool = False) -> list[Event]:
        where, params = ["1"], []
        if session_id is not None:
            where.append("session_id = ?")
            params.append(v.record_id("session id", session_id))
        if trial_id is not None:
            where.append("trial_id = ?")
            params.append(v.record_id("trial id", trial_id))
        if unacknowledged_only:
            where.append("acknowledged = 0")
        return [Event.from_row(r) for r in self.db.query(
            f"SELECT * FROM events WHERE {' AND '.join(where)} ORDER BY id", params)]


def _score(field: str, value: object) -> int | None:
    """A 0-10 score (pain, fatigue), or None where it was not asked."""
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or not 0 <= value <= 10:
        raise v.fail(field, f"must be a whole number from 0 to 10, or none, got {value!r}")
    return value
