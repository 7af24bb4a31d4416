"""Frozen records the session store returns, one per table row.

Text the database holds as NULL when absent (notes, a stop reason, an event's detail) reads
as "" here, so callers keep plain strings; a firmware version stays None.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from typing import Any

from glove.calibration_hand_fit import HandIdentification
from glove.device import ACTUATORS
from sessions.schema import (
    HAND_PROFILE_FIELDS,
    HAND_REST_FIELDS,
    force_rms_col,
    interval_cols,
    limit_col,
    position_rms_col,
    range_col,
)


@dataclass(frozen=True)
class Patient:
    """A patient, known only by a pseudonymous code.

    force_limits: per actuator (ACTUATORS order), N for the digits, N·m for the thumb CMC.
    range_limits_frac: per actuator, the largest fraction of its stroke the glove may close.
    """

    id: int
    code: str
    hand_side: str
    notes: str
    force_limits: tuple[float, ...]
    range_limits_frac: tuple[float, ...]
    created_at: str
    updated_at: str
    archived_at: str | None = None   # UTC; None: active

    @property
    def archived(self) -> bool:
        return self.archived_at is not None

    def force_limit(self, actuator: str) -> float:
        return self.force_limits[ACTUATORS.index(actuator)]

    @staticmethod
    def from_row(row: dict[str, Any]) -> Patient:
        return Patient(
            id=row["id"], code=row["code"], hand_side=row["hand_side"], notes=row["notes"] or "",
            force_limits=tuple(row[limit_col(a)] for a in ACTUATORS),
            range_limits_frac=tuple(row[range_col(a)] for a in ACTUATORS),
            created_at=row["created_at"], updated_at=row["updated_at"],
            archived_at=row.get("archived_at"))


@dataclass(frozen=True)
class PatientChange:
    """One changed field of a patient (limits as numbers, in their column's unit)."""

    id: int
    patient_id: int
    field: str
    old_value: str | None
    new_value: str | None
    changed_by: str
    changed_at: str

    @staticmethod
    def from_row(row: dict[str, Any]) -> PatientChange:
        return PatientChange(**{k: row[k] for k in PatientChange.__dataclass_fields__})


@dataclass(frozen=True)
class Glove:
    """A glove by identity; firmware_version is None where there is none (the simulation)."""

    id: int
    identity: str
    firmware_version: str | None
    created_at: str

    @staticmethod
    def from_row(row: dict[str, Any]) -> Glove:
        return Glove(row["id"], row["identity"], row["firmware_version"], row["created_at"])


@dataclass(frozen=True)
class Calibration:
    """One fitted calibration of a glove. Versions count up per (glove, kind).

    max_error is in `error_unit` (N for current_force and fsr, N·m for current_torque).
    """

    id: int
    glove_id: int
    kind: str
    version: int
    coefficients: dict[str, Any]
    mape_pct: float | None
    max_error: float | None
    error_unit: str
    n_fit: int | None
    n_validate: int | None
    operator: str
    active: bool
    created_at: str

    @staticmethod
    def from_row(row: dict[str, Any]) -> Calibration:
        return Calibration(
            id=row["id"], glove_id=row["glove_id"], kind=row["kind"], version=row["version"],
            coefficients=json.loads(row["coefficients_json"]), mape_pct=row["mape_pct"],
            max_error=row["max_error"], error_unit=row["error_unit"], n_fit=row["n_fit"],
            n_validate=row["n_validate"], operator=row["operator"], active=bool(row["active"]),
            created_at=row["created_at"])


@dataclass(frozen=True)
class Session:
    """One sitting of a patient on a glove, with the firmware it ran (None: simulation)."""

    id: int
    patient_id: int
    glove_id: int
    operator: str
    device_kind: str
    firmware_version: str | None
    notes: str
    started_at: str
    ended_at: str | None
    end_reason: str | None

    @staticmethod
    def from_row(row: dict[str, Any]) -> Session:
        values = {k: row[k] for k in Session.__dataclass_fields__}
        values["notes"] = row["notes"] or ""
        return Session(**values)


@dataclass(frozen=True)
class Trial:
    """One grasp attempt. status: running, completed, stopped (operator or safety) or
    interrupted (the recording process ended without closing it). device_t0_us: the device
    clock at the trial's first sample (its samples' `t_us` count from there); None before
    the first sample."""

    id: int
    session_id: int
    grasp_type: str
    object_name: str
    policy_name: str
    policy_version: str
    seed: int | None
    status: str
    success: bool | None
    peak_force_n: float | None
    peak_torque_nm: float | None
    slip_m: float | None
    duration_s: float | None
    samples_dropped: int
    stop_reason: str
    started_at: str
    ended_at: str | None
    device_t0_us: int | None = None
    hand_id: int | None = None
    """The patient's identified hand its simulation ran on (None: the default hand, or a
    trial on the glove)."""
    operator: str | None = None
    """Who ran it: the operator signed in and in control (None: recorded before accounts)."""

    @staticmethod
    def from_row(row: dict[str, Any]) -> Trial:
        values = {k: row[k] for k in Trial.__dataclass_fields__}
        values["success"] = None if row["success"] is None else bool(row["success"])
        values["stop_reason"] = row["stop_reason"] or ""
        return Trial(**values)


@dataclass(frozen=True)
class Event:
    """Something a reviewer must see: a safety stop, a fault, an operator action, a lost link,
    dropped samples or an interrupted trial. t_s is device time where known."""

    id: int
    session_id: int | None
    """None: the station's own event, outside any session (`SessionStore.station_events`)."""
    trial_id: int | None
    t_s: float | None
    kind: str
    detail: str
    faults: int | None
    created_at: str
    acknowledged: bool
    acknowledged_by: str | None
    acknowledged_at: str | None
    operator: str | None = None
    """Who was signed in and in control when it happened (None: before accounts, or the
    machine alone)."""

    @staticmethod
    def from_row(row: dict[str, Any]) -> Event:
        values = {k: row[k] for k in Event.__dataclass_fields__}
        values["acknowledged"] = bool(row["acknowledged"])
        values["detail"] = row["detail"] or ""
        return Event(**values)


@dataclass(frozen=True)
class Operator:
    """A therapist's or engineer's account (`sessions.store_operators`); never its secret."""

    id: int
    name: str
    role: str
    created_at: str
    disabled_at: str | None

    @property
    def engineer(self) -> bool:
        return self.role == "engineer"

    @staticmethod
    def from_row(row: dict[str, Any]) -> Operator:
        return Operator(id=row["id"], name=row["name"], role=row["role"],
                        created_at=row["created_at"], disabled_at=row["disabled_at"])


@dataclass(frozen=True)
class SecurityEvent:
    """What the web front door refused: a foreign Origin or Host, a wrong access code, a
    forged GUI message. `source` is the peer address; `detail` never holds a code."""

    id: int
    kind: str
    source: str
    detail: str
    created_at: str

    @staticmethod
    def from_row(row: dict[str, Any]) -> SecurityEvent:
        return SecurityEvent(id=row["id"], kind=row["kind"], source=row["source"] or "",
                             detail=row["detail"] or "", created_at=row["created_at"])


@dataclass(frozen=True)
class TrialVerdict:
    """The therapist's verdict on a glove trial: outcome held, partly or dropped; pain and
    fatigue 0-10 where asked (None where not); a note; who judged and when (ISO UTC)."""

    trial_id: int
    outcome: str
    pain: int | None
    fatigue: int | None
    note: str | None
    judged_by: str
    judged_at: str

    @staticmethod
    def from_row(row: dict[str, Any]) -> TrialVerdict:
        return TrialVerdict(**{k: row[k] for k in TrialVerdict.__dataclass_fields__})


@dataclass(frozen=True)
class HandRecord:
    """One run of the hand-stiffness identification on a patient (issue 19); versions count
    up per patient. `profile` is the estimate as `sim.model.PatientProfile`'s fields (empty
    unless identified), `intervals` their 95 % intervals (lo, hi); `identification` the whole
    result (each digit's fit and plot). `glove_identity` and `firmware_version`: the glove
    it was measured on; `active`: the hand the patient's previews use."""

    id: int
    patient_id: int
    patient_code: str
    glove_id: int
    glove_identity: str
    firmware_version: str | None
    version: int
    status: str
    model: str | None
    profile: dict[str, float]
    intervals: dict[str, tuple[float, float]]
    confidence: float
    reason: str | None
    faults: int
    identification: HandIdentification
    operator: str
    active: bool
    created_at: str

    @staticmethod
    def from_row(row: dict[str, Any]) -> HandRecord:
        identified = row["status"] == "identified"
        fields = HAND_PROFILE_FIELDS if identified else ()
        rest = HAND_REST_FIELDS if identified else ()
        return HandRecord(
            id=row["id"], patient_id=row["patient_id"], patient_code=row["patient_code"],
            glove_id=row["glove_id"], glove_identity=row["glove_identity"],
            firmware_version=row["firmware_version"], version=row["version"],
            status=row["status"], model=row["model"],
            profile={f: float(row[f]) for f in fields + rest},
            intervals={f: (float(row[interval_cols(f)[0]]), float(row[interval_cols(f)[1]]))
                       for f in fields},
            confidence=row["confidence"], reason=row["reason"], faults=row["faults"],
            identification=HandIdentification.from_dict(json.loads(row["identification_json"])),
            operator=row["operator"], active=bool(row["active"]), created_at=row["created_at"])


@dataclass(frozen=True)
class TrialDivergence:
    """How far a glove trial departed from the simulation's replay of its commands: RMS per
    actuator (ACTUATORS order) of measured position, m (rad for thumb_cmc), and force, N
    (N·m), over n_samples periods, on the identified hand `hand_id` (None: default hand)."""

    trial_id: int
    hand_id: int | None
    n_samples: int
    position_rms: tuple[float, ...]
    force_rms: tuple[float, ...]
    created_at: str

    @staticmethod
    def from_row(row: dict[str, Any]) -> TrialDivergence:
        return TrialDivergence(row["trial_id"], row["hand_id"], row["n_samples"],
                               tuple(row[position_rms_col(a)] for a in ACTUATORS),
                               tuple(row[force_rms_col(a)] for a in ACTUATORS),
                               row["created_at"])


@dataclass(frozen=True)
class DivergenceTrendPoint:
    """A session's mean divergence over its glove trials that have one (units as in
    `TrialDivergence`)."""

    session_id: int
    started_at: str
    n_trials: int
    position_rms: tuple[float, ...]
    force_rms: tuple[float, ...]

    @staticmethod
    def from_row(row: dict[str, Any]) -> DivergenceTrendPoint:
        return DivergenceTrendPoint(row["session_id"], row["started_at"], row["n_trials"],
                                    tuple(row[position_rms_col(a)] for a in ACTUATORS),
                                    tuple(row[force_rms_col(a)] for a in ACTUATORS))
