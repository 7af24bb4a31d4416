"""The session store's hand identifications (issue 19): each run of the hand-stiffness
procedure on a patient, as a version per patient, like a glove's calibrations; the active one
is the hand the simulation preview uses for that patient.

An identified hand is stored with its estimate (PatientProfile's fields, each >= 0) and 95 %
interval in columns a plain SQL client reads, and the whole result
(`HandIdentification.to_dict`: each digit's fit and plot, the diagnostics) as JSON. A failed
or cancelled run is stored too, with why (its reason and the glove's fault bits), never
active: the record shows the procedure was tried and what stopped it.
"""

from __future__ import annotations

import json
from typing import Any

from glove.calibration_hand_fit import PROFILE_FIELDS, HandIdentification
from sessions import validate as v
from sessions.db import insert_row, one_row, utc_now, write_txn
from sessions.records import HandRecord
from sessions.schema import (
    HAND_MODELS,
    HAND_PROFILE_FIELDS,
    HAND_REST_FIELDS,
    HAND_REST_MAX_RAD,
    HAND_STATUSES,
    interval_cols,
)
from sessions.store_base import StoreBase, locked

_SELECT = ("SELECT h.*, g.identity AS glove_identity, p.code AS patient_code"
           " FROM hand_identifications h JOIN gloves g ON g.id = h.glove_id"
           " JOIN patients p ON p.id = h.patient_id")


def hand_columns(ident: HandIdentification) -> dict[str, Any]:
    """The estimate's columns of a result (all NULL unless identified; the rest angles it
    was fitted about are always kept), checked: every
    estimate finite, its value >= 0 (a negative stiffness or damping is no passive hand) and
    inside its interval; each error names the field."""
    status = v.choice("identification status", ident.status, HAND_STATUSES)
    cols: dict[str, Any] = {"status": status, "model": None}
    for f, rest in zip(HAND_REST_FIELDS, ident.finger_rest_rad, strict=True):
        cols[f] = v.number(f"hand {f}", rest, lo=0.0, hi=HAND_REST_MAX_RAD)
    for f in HAND_PROFILE_FIELDS:
        cols[f] = None
        cols.update(dict.fromkeys(interval_cols(f)))
    if status != "identified":
        return cols
    cols["model"] = v.choice("identification model", ident.model, HAND_MODELS)
    by_field = {PROFILE_FIELDS[k]: e for k, e in ident.hand.items() if k in PROFILE_FIELDS}
    unknown = sorted(set(ident.hand) - set(PROFILE_FIELDS))
    if unknown:
        raise v.fail("identification hand", f"unknown joint group(s) {', '.join(unknown)}; "
                                            f"expected {', '.join(PROFILE_FIELDS)}")
    for f in HAND_PROFILE_FIELDS:
        e = by_field.get(f)
        if e is None:
            raise v.fail(f"hand estimate {f}", "missing from the identification")
        value = v.number(f"hand estimate {f}", e.value, lo=0.0)
        lo_col, hi_col = interval_cols(f)
        lo = v.number(f"hand estimate {f} interval low", e.lo)
        hi = v.number(f"hand estimate {f} interval high", e.hi)
        if not lo <= value <= hi:
            raise v.fail(f"hand estimate {f}", f"{value:g} must lie in its interval "
                                               f"[{lo:g}, {hi:g}]")
        cols[f], cols[lo_col], cols[hi_col] = value, lo, hi
    return cols


class HandQueries(StoreBase):
    """A patient's hand identifications and the active one."""

    @locked
    def add_hand_identification(self, patient_code: str, glove_identity: str,
                                ident: HandIdentification, *, operator: str,
                                activate: bool | None = None) -> HandRecord:
        """Store a hand identification as the patient's next version, measured on a
        registered glove (its firmware version is kept with it). activate (default: when
        identified) makes it the hand the patient's previews use; a failed or cancelled one
        cannot be, and must say why (`reason`)."""
        patient = self._get_patient(patient_code)
        glove = self._get_glove(glove_identity)
        if not isinstance(ident, HandIdentification):
            raise v.fail("identification", f"must be a HandIdentification, got "
                                           f"{type(ident).__name__}")
        row = hand_columns(ident)
        identified = row["status"] == "identified"
        if activate is None:
            activate = identified
        if activate and not identified:
            raise v.fail("activate", f"only an identified hand can be the one previews use "
                                     f"(this one {row['status']})")
        reason = v.text("identification reason", ident.reason, max_len=v.MAX_NOTES_LEN,
                        required=not identified) or None
        confidence = v.number("identification confidence", ident.confidence, lo=0.0,
                              lo_open=True)
        if confidence >= 1:
            raise v.fail("identification confidence", f"must be below 1, got {confidence}")
        try:
            ident_json = json.dumps(ident.to_dict(), allow_nan=False, sort_keys=True)
        except ValueError as exc:
            raise v.fail("identification", f"must hold finite numbers only ({exc})") from exc
        row.update({"patient_id": patient.id, "glove_id": glove.id,
                    "firmware_version": glove.firmware_version, "confidence": confidence,
                    "reason": reason, "faults": v.integer("identification faults",
                                                          ident.faults, lo=0),
                    "identification_json": ident_json,
                    "operator": v.text("operator", operator), "active": int(bool(activate)),
                    "created_at": utc_now()})
        with write_txn(self.db):
            row["version"] = 1 + next(self.db.query(
                "SELECT COALESCE(MAX(version), 0) AS n FROM hand_identifications"
                " WHERE patient_id = ?", (patient.id,)))["n"]
            if activate:
                self.db.execute("UPDATE hand_identifications SET active = 0"
                                " WHERE patient_id = ?", (patient.id,))
            hand_id = insert_row(self.db, "hand_identifications", row)
        return self._get_hand(hand_id)

    @locked
    def get_hand_identification(self, hand_id: int) -> HandRecord:
        return self._get_hand(hand_id)

    @locked
    def active_hand(self, patient_code: str) -> HandRecord | None:
        """The patient's active identified hand (the one previews use); None: none yet."""
        patient = self._get_patient(patient_code)
        row = next(self.db.query(_SELECT + " WHERE h.patient_id = ? AND h.active = 1",
                                 (patient.id,)), None)
        return None if row is None else HandRecord.from_row(row)

    @locked
    def hand_history(self, patient_code: str) -> list[HandRecord]:
        """Every stored run for the patient, identified or not, oldest first."""
        patient = self._get_patient(patient_code)
        return [HandRecord.from_row(r) for r in self.db.query(
            _SELECT + " WHERE h.patient_id = ? ORDER BY h.version", (patient.id,))]

    @locked
    def activate_hand(self, hand_id: int) -> HandRecord:
        """Make an earlier identified hand the patient's active one again (roll back)."""
        hand = self._get_hand(hand_id)
        if hand.status != "identified":
            raise v.fail("hand identification", f"{hand.id} {hand.status}: only an "
                                                "identified hand can be the one previews use")
        with write_txn(self.db):
            self.db.execute("UPDATE hand_identifications SET active = 0 WHERE patient_id = ?",
                            (hand.patient_id,))
            self.db.execute("UPDATE hand_identifications SET active = 1 WHERE id = ?",
                            (hand.id,))
        return self._get_hand(hand.id)

    def _get_hand(self, hand_id: int) -> HandRecord:
        hand_id = v.record_id("hand identification id", hand_id)
        return HandRecord.from_row(one_row(self.db, _SELECT + " WHERE h.id = ?", (hand_id,),
                                           f"hand identification {hand_id}"))

