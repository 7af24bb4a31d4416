"""The session store's glove and calibration queries: gloves by identity, calibrations as
versions per (glove, kind), the active one of each kind, roll back."""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from sessions import validate as v
from sessions.db import insert_row, utc_now, write_txn
from sessions.records import Calibration, Glove
from sessions.schema import CALIBRATION_KINDS
from sessions.store_base import StoreBase, locked

ERROR_UNITS = {"current_force": "N", "current_torque": "N·m", "fsr": "N"}
NO_FIRMWARE = "n/a"
"""What `glove.device.DeviceInfo.firmware_version` says for a glove without firmware."""


class GloveQueries(StoreBase):
    """Gloves and their calibration versions."""

    @locked
    def register_glove(self, identity: str, firmware_version: str | None) -> Glove:
        """Get or add a glove by identity (serial number, or "sim"); a new firmware version
        replaces the stored one (each session keeps the version it ran). None, or the
        `DeviceInfo` placeholder "n/a" of a glove without firmware (the simulation), is
        stored as NULL."""
        identity = v.text("glove identity", identity)
        firmware = (None if firmware_version is None or firmware_version == NO_FIRMWARE
                    else v.text("firmware_version", firmware_version))
        with write_txn(self.db):
            self.db.execute(
                "INSERT INTO gloves (identity, firmware_version, created_at) VALUES (?, ?, ?)"
                " ON CONFLICT (identity) DO UPDATE SET firmware_version = excluded.firmware_version",
                (identity, firmware, utc_now()))
        return self._get_glove(identity)

    @locked
    def get_glove(self, identity: str) -> Glove:
        return self._get_glove(identity)

    @locked
    def add_calibration(self, glove_identity: str, kind: str, coefficients: Mapping[str, Any],
                        *, operator: str, mape_pct: float | None = None,
                        max_error: float | None = None, n_fit: int | None = None,
                        n_validate: int | None = None, activate: bool = True) -> Calibration:
        """Store a fitted calibration as the next version for (glove, kind). With activate,
        it becomes the one new sessions use. max_error is in N (current_force, fsr) or N·m
        (current_torque). coefficients must be JSON-serializable."""
        glove = self._get_glove(glove_identity)
        kind = v.choice("calibration kind", kind, CALIBRATION_KINDS)
        if not isinstance(coefficients, Mapping) or not coefficients:
            raise v.fail("coefficients", "must be a non-empty mapping")
        try:
            coeff_json = json.dumps(dict(coefficients), allow_nan=False, sort_keys=True)
        except (TypeError, ValueError) as exc:
            raise v.fail("coefficients", f"must be JSON numbers, lists and strings ({exc})"
                         ) from exc
        row = {
            "glove_id": glove.id, "kind": kind, "coefficients_json": coeff_json,
            "mape_pct": v.optional_number("mape_pct", mape_pct, lo=0.0),
            "max_error": v.optional_number("max_error", max_error, lo=0.0),
            "error_unit": ERROR_UNITS[kind],
            "n_fit": None if n_fit is None else v.integer("n_fit", n_fit, lo=1),
            "n_validate": None if n_validate is None else v.integer("n_validate", n_validate,
                                                                    lo=1),
            "operator": v.text("operator", operator), "active": int(bool(activate)),
            "created_at": utc_now()}
        with write_txn(self.db):
            row["version"] = 1 + next(self.db.query(
                "SELECT COALESCE(MAX(version), 0) AS n FROM calibrations"
                " WHERE glove_id = ? AND kind = ?", (glove.id, kind)))["n"]
            if activate:
                self.db.execute("UPDATE calibrations SET active = 0 WHERE glove_id = ?"
                                " AND kind = ?", (glove.id, kind))
            cal_id = insert_row(self.db, "calibrations", row)
        return self._get_calibration(cal_id)

    @locked
    def get_calibration(self, calibration_id: int) -> Calibration:
        return self._get_calibration(calibration_id)

    @locked
    def activate_calibration(self, calibration_id: int) -> Calibration:
        """Make an earlier calibration version the active one again (roll back)."""
        cal = self._get_calibration(calibration_id)
        with write_txn(self.db):
            self.db.execute("UPDATE calibrations SET active = 0 WHERE glove_id = ? AND kind = ?",
                            (cal.glove_id, cal.kind))
            self.db.execute("UPDATE calibrations SET active = 1 WHERE id = ?", (cal.id,))
        return self._get_calibration(cal.id)

    @locked
    def active_calibrations(self, glove_identity: str) -> dict[str, Calibration]:
        """The active calibration of each kind a glove has, by kind."""
        glove = self._get_glove(glove_identity)
        rows = self.db.query("SELECT * FROM calibrations WHERE glove_id = ? AND active = 1"
                             " ORDER BY kind", (glove.id,))
        return {r["kind"]: Calibration.from_row(r) for r in rows}

    @locked
    def calibration_history(self, glove_identity: str, kind: str | None = None
                            ) -> list[Calibration]:
        glove = self._get_glove(glove_identity)
        sql = "SELECT * FROM calibrations WHERE glove_id = ?"
        params: list[Any] = [glove.id]
        if kind is not None:
            sql += " AND kind = ?"
            params.append(v.choice("calibration kind", kind, CALIBRATION_KINDS))
        return [Calibration.from_row(r)
                for r in self.db.query(sql + " ORDER BY kind, version", params)]
