"""The session store's patient queries: pseudonymous patients, their per-actuator force and
range limits (never above the device's, `glove.limits`), and the audit of every change."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

from glove.device import ACTUATORS
from sessions import validate as v
from sessions.db import insert_row, utc_now, write_txn
from sessions.errors import SessionStoreError
from sessions.records import Patient, PatientChange
from sessions.schema import HAND_SIDES, limit_col, range_col
from sessions.store_base import StoreBase, locked


class PatientQueries(StoreBase):
    """Patients: create, read, list, update and archive (audited)."""

    def _limits(self, force_limits: Any, range_limits_frac: Any
                ) -> tuple[tuple[float, ...], tuple[float, ...]]:
        device_max = list(self.limits.force_max)
        forces = v.per_actuator("force_limits", force_limits, ACTUATORS, device_max, device_max)
        ranges = v.per_actuator("range_limits_frac", range_limits_frac, ACTUATORS,
                                [1.0] * len(ACTUATORS), [1.0] * len(ACTUATORS), lo_open=False)
        return forces, ranges

    @locked
    def create_patient(self, code: str, hand_side: str, *, notes: str = "",
                       force_limits: Mapping[str, float] | Sequence[float] | None = None,
                       range_limits_frac: Mapping[str, float] | Sequence[float] | None = None
                       ) -> Patient:
        """Add a patient. force_limits (N for digits, N·m for thumb_cmc, at most the device
        limits of 13 N / 0.35 N·m) and range_limits_frac (0-1 of each stroke) default to the
        device's full range; give a mapping for some actuators or a sequence for all."""
        code = v.patient_code(code)
        side = v.choice("hand_side", hand_side, HAND_SIDES)
        notes_or_null = v.text("notes", notes, max_len=v.MAX_NOTES_LEN, required=False) or None
        forces, ranges = self._limits(force_limits, range_limits_frac)
        now = utc_now()
        row = {"code": code, "hand_side": side, "notes": notes_or_null, "created_at": now,
               "updated_at": now,
               **{limit_col(a): f for a, f in zip(ACTUATORS, forces, strict=True)},
               **{range_col(a): r for a, r in zip(ACTUATORS, ranges, strict=True)}}
        with write_txn(self.db):
            if next(self.db.query("SELECT 1 FROM patients WHERE code = ?", (code,)), None):
                raise SessionStoreError(f"patient code: {code!r} already exists")
            insert_row(self.db, "patients", row)
        return self._get_patient(code)

    @locked
    def get_patient(self, code: str) -> Patient:
        return self._get_patient(code)

    @locked
    def list_patients(self, *, include_archived: bool = True) -> list[Patient]:
        where = "" if include_archived else " WHERE archived_at IS NULL"
        return [Patient.from_row(r)
                for r in self.db.query(f"SELECT * FROM patients{where} ORDER BY code")]

    @locked
    def set_archived(self, code: str, archived: bool, *, changed_by: str) -> Patient:
        """Archive a patient (every record kept; the app runs no grasp for them) or restore
        one; kept in `patient_changes` with who did it. Archiving an archived patient, or
        restoring an active one, changes nothing."""
        changed_by = v.text("changed_by", changed_by)
        old = self._get_patient(code)
        if old.archived == archived:
            return old
        now = utc_now()
        new = now if archived else None
        with write_txn(self.db):
            self.db.table("patients").update(old.id, {"archived_at": new, "updated_at": now})
            self.db.table("patient_changes").insert(
                {"patient_id": old.id, "field": "archived_at", "old_value": old.archived_at,
                 "new_value": new, "changed_by": changed_by, "changed_at": now})
        return self._get_patient(old.code)

    @locked
    def update_patient(self, code: str, *, changed_by: str, hand_side: str | None = None,
                       notes: str | None = None,
                       force_limits: Mapping[str, float] | Sequence[float] | None = None,
                       range_limits_frac: Mapping[str, float] | Sequence[float] | None = None
                       ) -> Patient:
        """Change a patient's hand side, notes or limits (a mapping changes only the
        actuators it names). Each changed field is kept in `patient_changes` with who
        changed it (`changed_by`, the operator)."""
        changed_by = v.text("changed_by", changed_by)
        old = self._get_patient(code)
        merged_f = dict(zip(ACTUATORS, old.force_limits, strict=True))
        merged_r = dict(zip(ACTUATORS, old.range_limits_frac, strict=True))
        if force_limits is not None and isinstance(force_limits, Mapping):
            merged_f.update(force_limits)
        elif force_limits is not None:
            merged_f = force_limits  # type: ignore[assignment]
        if range_limits_frac is not None and isinstance(range_limits_frac, Mapping):
            merged_r.update(range_limits_frac)
        elif range_limits_frac is not None:
            merged_r = range_limits_frac  # type: ignore[assignment]
        forces, ranges = self._limits(merged_f, merged_r)
        changes: dict[str, Any] = {
            "updated_at": utc_now(),
            **{limit_col(a): f for a, f in zip(ACTUATORS, forces, strict=True)},
            **{range_col(a): r for a, r in zip(ACTUATORS, ranges, strict=True)}}
        if hand_side is not None:
            changes["hand_side"] = v.choice("hand_side", hand_side, HAND_SIDES)
        if notes is not None:
            changes["notes"] = v.text("notes", notes, max_len=v.MAX_NOTES_LEN,
                                      required=False) or None  # absent notes are NULL
        before = next(self.db.query("SELECT * FROM patients WHERE id = ?", (old.id,)))
        audit = [{"patient_id": old.id, "field": k, "old_value": _audit_text(before[k]),
                  "new_value": _audit_text(val), "changed_by": changed_by,
                  "changed_at": changes["updated_at"]}
                 for k, val in changes.items() if k != "updated_at" and before[k] != val]
        if audit:
            with write_txn(self.db):
                self.db.table("patients").update(old.id, changes)
                self.db.table("patient_changes").insert_all(audit)
        return self._get_patient(old.code)

    @locked
    def patient_changes(self, code: str) -> list[PatientChange]:
        """A patient's change history, oldest first."""
        patient = self._get_patient(code)
        return [PatientChange.from_row(r) for r in self.db.query(
            "SELECT * FROM patient_changes WHERE patient_id = ? ORDER BY id", (patient.id,))]


def _audit_text(value: Any) -> str | None:
    return None if value is None else repr(value) if isinstance(value, float) else str(value)
