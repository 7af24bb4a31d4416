"""The session store: patients, gloves, calibrations, sessions, trials and events in SQLite.

One SQLite file (WAL mode, foreign keys on) holds everything. A `SessionStore` is safe to
share between threads (one lock around its connection); samples go through the `Recorder`,
whose writer thread owns a second connection. Every statement is parameterized.

Interrupted work: every read-write store holds a shared advisory lock on `<db>.lock` for
its lifetime. Opening a store when no other live process holds it (the recording process
crashed or was killed) marks trials left `running` as `interrupted` and closes open sessions
as `interrupted`. While another store is open, nothing is touched: its trials are live.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import functools
import json
import os
import sqlite3
import threading
from collections.abc import Callable, Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any, Concatenate, ParamSpec, TypeVar
from urllib.parse import quote

import sqlite_utils

from glove.device import ACTUATORS, ROTARY, DeviceKind
from glove.grasps import GRASP_TYPES
from glove.params import default_params
from sessions import validate as v
from sessions.errors import NotFoundError, SchemaError, SessionStoreError
from sessions.records import Calibration, Event, Glove, Patient, PatientChange, Session, Trial
from sessions.schema import (
    CALIBRATION_KINDS,
    DEVICE_KINDS,
    EVENT_KINDS,
    HAND_SIDES,
    SCHEMA_VERSION,
    limit_col,
    measured_col,
    migrate,
    range_col,
    schema_version,
)

try:  # POSIX advisory locks; elsewhere recovery runs only when asked for.
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]

DEFAULT_DB_PATH = Path(os.environ.get("EXOGLOVE_DB", "~/.local/share/exoglove/sessions.db"))
BUSY_TIMEOUT_S = 10.0
PAGE_SIZE_BYTES = 16384
END_STATUSES = ("completed", "stopped", "interrupted")
ERROR_UNITS = {"current_force": "N", "current_torque": "N·m", "fsr": "N"}
INTERRUPTED_REASON = "the recording process ended without closing the trial (crash or kill)"


def utc_now() -> str:
    """Wall-clock time as ISO 8601 UTC text with microseconds (sorts as text)."""
    return dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


def connect(path: str | Path, *, readonly: bool = False,
            synchronous: str = "NORMAL") -> sqlite_utils.Database:
    """A connection with foreign keys on, a busy timeout and (read-write) WAL mode.

    synchronous NORMAL in WAL mode keeps every committed transaction through a process crash
    or kill -9; FULL also keeps it through power loss, at one fsync per commit.
    """
    path = Path(path).expanduser()
    if readonly:
        if not path.is_file():
            raise FileNotFoundError(f"{path}: no session database there")
        conn = sqlite3.connect(f"file:{quote(str(path.resolve()))}?mode=ro", uri=True,
                               timeout=BUSY_TIMEOUT_S, check_same_thread=False)
    else:
        path.parent.mkdir(parents=True, exist_ok=True)
        conn = sqlite3.connect(str(path), timeout=BUSY_TIMEOUT_S, check_same_thread=False)
    db = sqlite_utils.Database(conn, execute_plugins=False)
    db.execute("PRAGMA foreign_keys = ON")
    if not readonly and schema_version(db) == 0 and not db.table_names():
        # A new file: 16 KiB pages hold the wide sample rows with less B-tree overhead
        # (about 7 % faster inserts here). Only takes effect before the first table.
        db.execute(f"PRAGMA page_size = {PAGE_SIZE_BYTES}")
    if not readonly:
        db.enable_wal()
        db.execute(f"PRAGMA synchronous = {v.choice('synchronous', synchronous, ('NORMAL', 'FULL'))}")
    return db


@contextlib.contextmanager
def write_txn(db: sqlite_utils.Database) -> Iterator[sqlite_utils.Database]:
    """BEGIN IMMEDIATE ... COMMIT: take the write lock up front so reads inside the
    transaction cannot go stale under another writer."""
    db.conn.execute("BEGIN IMMEDIATE")
    try:
        yield db
    except BaseException:
        if db.conn.in_transaction:
            db.conn.execute("ROLLBACK")
        raise
    else:
        db.conn.execute("COMMIT")


def _one(db: sqlite_utils.Database, sql: str, params: Sequence[Any], what: str
         ) -> dict[str, Any]:
    row = next(db.query(sql, params), None)
    if row is None:
        raise NotFoundError(f"{what} not found")
    return row


# --- writes shared by the store and the recorder's writer thread ---------------------------

def insert_event(db: sqlite_utils.Database, session_id: int, kind: str, detail: str = "", *,
                 trial_id: int | None = None, t_s: float | None = None,
                 faults: int | None = None) -> int:
    cur = db.execute(
        "INSERT INTO events (session_id, trial_id, t_s, kind, detail, faults, created_at)"
        " VALUES (?, ?, ?, ?, ?, ?, ?)",
        (session_id, trial_id, t_s, kind, detail, faults, utc_now()))
    return int(cur.lastrowid or 0)


def _sample_summary(db: sqlite_utils.Database, trial_id: int) -> dict[str, Any]:
    linear = ", ".join(f"MAX({measured_col(a)})" for a in ACTUATORS[:ROTARY])
    row = db.execute(
        f"SELECT MAX({linear}), MAX({measured_col(ACTUATORS[ROTARY])}), MIN(t_s), MAX(t_s),"
        " COUNT(*) FROM samples WHERE trial_id = ?", (trial_id,)).fetchone()
    peak_f, peak_t, t0, t1, n = row
    return {"peak_force_n": peak_f, "peak_torque_nm": peak_t,
            "duration_s": (t1 - t0) if n else None, "n": n}


def finish_trial(db: sqlite_utils.Database, trial_id: int, *, status: str,
                 success: bool | None = None, peak_force_n: float | None = None,
                 peak_torque_nm: float | None = None, slip_m: float | None = None,
                 duration_s: float | None = None, stop_reason: str = "",
                 samples_dropped: int = 0, ended_at: str | None = None) -> None:
    """Close a running trial (ended_at: now unless given). Peak force, peak torque and
    duration not given are taken from its samples (largest measured digit force, thumb CMC
    torque, time span)."""
    summary = _sample_summary(db, trial_id)
    cur = db.execute(
        "UPDATE trials SET status = ?, success = ?, peak_force_n = ?, peak_torque_nm = ?,"
        " slip_m = ?, duration_s = ?, stop_reason = ?, samples_dropped = samples_dropped + ?,"
        " ended_at = ? WHERE id = ? AND status = 'running'",
        (status, None if success is None else int(success),
         summary["peak_force_n"] if peak_force_n is None else peak_force_n,
         summary["peak_torque_nm"] if peak_torque_nm is None else peak_torque_nm,
         slip_m, summary["duration_s"] if duration_s is None else duration_s,
         stop_reason, samples_dropped, ended_at or utc_now(), trial_id))
    if cur.rowcount != 1:
        row = next(db.query("SELECT status FROM trials WHERE id = ?", (trial_id,)), None)
        if row is None:
            raise NotFoundError(f"trial {trial_id} not found")
        raise SessionStoreError(f"trial {trial_id}: already ended ({row['status']})")


def recover_interrupted(db: sqlite_utils.Database) -> list[int]:
    """Mark trials left running as interrupted (with an event each) and close open sessions
    at their last activity. Call only when no live process is recording. Returns trial ids."""
    with write_txn(db):
        running = list(db.query(
            "SELECT id, session_id, started_at FROM trials WHERE status = 'running' ORDER BY id"))
        for trial in running:
            # It ended about when its last sample was taken: started_at + the samples' span.
            span_s = _sample_summary(db, trial["id"])["duration_s"] or 0.0
            finish_trial(db, trial["id"], status="interrupted", stop_reason=INTERRUPTED_REASON,
                         ended_at=_iso_plus(trial["started_at"], span_s))
        db.execute(
            "UPDATE sessions SET end_reason = 'interrupted', ended_at = MAX(started_at,"
            " COALESCE((SELECT MAX(COALESCE(ended_at, started_at)) FROM trials"
            "           WHERE trials.session_id = sessions.id), ''),"
            " COALESCE((SELECT MAX(created_at) FROM events"
            "           WHERE events.session_id = sessions.id), ''))"
            " WHERE ended_at IS NULL")
        for trial in running:  # logged now, when the interruption was found
            insert_event(db, trial["session_id"], "interrupted", INTERRUPTED_REASON,
                         trial_id=trial["id"])
    return [t["id"] for t in running]


def _iso_plus(iso: str, seconds: float) -> str:
    """An `utc_now()` timestamp plus some seconds, in the same format."""
    try:
        t = dt.datetime.strptime(iso, "%Y-%m-%dT%H:%M:%S.%fZ")
    except ValueError:
        return iso
    return (t + dt.timedelta(seconds=seconds)).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


_P = ParamSpec("_P")
_R = TypeVar("_R")


def _locked(fn: Callable[Concatenate[SessionStore, _P], _R]
            ) -> Callable[Concatenate[SessionStore, _P], _R]:
    @functools.wraps(fn)
    def wrapper(self: SessionStore, *args: _P.args, **kwargs: _P.kwargs) -> _R:
        with self._lock:
            return fn(self, *args, **kwargs)
    return wrapper


class SessionStore:
    """Open (creating and migrating if needed) the session database at `path`.

    readonly: no migration, no recovery, no writes (for export and review tools).
    recover: mark trials left running by a dead process as interrupted (see module doc).
    """

    def __init__(self, path: str | Path = DEFAULT_DB_PATH, *, readonly: bool = False,
                 recover: bool = True) -> None:
        self.path = Path(path).expanduser()
        self.readonly = readonly
        self._lock = threading.RLock()
        self._lock_file: int | None = None
        self.db = connect(self.path, readonly=readonly)
        self.recovered_trials: tuple[int, ...] = ()
        try:
            self._open(recover)
        except BaseException:
            self.close()
            raise

    def _open(self, recover: bool) -> None:
        if self.readonly:
            found = schema_version(self.db)
            if found != SCHEMA_VERSION:
                raise SchemaError(f"{self.path}: schema version {found}, this software needs "
                                  f"{SCHEMA_VERSION}; open it read-write once to migrate")
            return
        migrate(self.db)
        if self._take_lock() and recover:
            self.recovered_trials = tuple(recover_interrupted(self.db))
        self._share_lock()

    # --- lifetime ------------------------------------------------------------------------

    def _take_lock(self) -> bool:
        """Open the lock file; True if no other live store holds it."""
        if fcntl is None:
            return False
        self._lock_file = os.open(f"{self.path}.lock", os.O_RDWR | os.O_CREAT, 0o600)
        try:
            fcntl.flock(self._lock_file, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            return False
        return True

    def _share_lock(self) -> None:
        if fcntl is not None and self._lock_file is not None:
            fcntl.flock(self._lock_file, fcntl.LOCK_SH)

    def close(self) -> None:
        with self._lock:
            self.db.conn.close()
            if self._lock_file is not None:
                os.close(self._lock_file)  # releases the flock
                self._lock_file = None

    def __enter__(self) -> SessionStore:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    @contextlib.contextmanager
    def reading(self) -> Iterator[sqlite_utils.Database]:
        """The connection, held under the store's lock, for read-only queries (review,
        export). One read transaction, so every query inside sees the same snapshot."""
        with self._lock:
            self.db.conn.execute("BEGIN")
            try:
                yield self.db
            finally:
                self.db.conn.execute("ROLLBACK")

    @property
    def schema_version(self) -> int:
        return schema_version(self.db)

    # --- patients ------------------------------------------------------------------------

    @staticmethod
    def _limits(force_limits: Any, range_limits_frac: Any
                ) -> tuple[tuple[float, ...], tuple[float, ...]]:
        act = default_params().actuators
        device_max = [act.linear_force_max_n] * ROTARY + [act.rotary_torque_max_nm]
        forces = v.per_actuator("force_limits", force_limits, ACTUATORS, device_max, device_max)
        ranges = v.per_actuator("range_limits_frac", range_limits_frac, ACTUATORS,
                                [1.0] * len(ACTUATORS), [1.0] * len(ACTUATORS), lo_open=False)
        return forces, ranges

    @_locked
    def create_patient(self, code: str, hand_side: str, *, notes: str = "",
                       force_limits: Mapping[str, float] | Sequence[float] | None = None,
                       range_limits_frac: Mapping[str, float] | Sequence[float] | None = None
                       ) -> Patient:
        """Add a patient. force_limits (N for digits, N·m for thumb_cmc, at most the device
        limits of 13 N / 0.35 N·m) and range_limits_frac (0-1 of each stroke) default to the
        device's full range; give a mapping for some actuators or a sequence for all."""
        code = v.patient_code(code)
        side = v.choice("hand_side", hand_side, HAND_SIDES)
        notes = v.text("notes", notes, max_len=v.MAX_NOTES_LEN, required=False)
        forces, ranges = self._limits(force_limits, range_limits_frac)
        now = utc_now()
        row = {"code": code, "hand_side": side, "notes": notes, "created_at": now,
               "updated_at": now,
               **{limit_col(a): f for a, f in zip(ACTUATORS, forces, strict=True)},
               **{range_col(a): r for a, r in zip(ACTUATORS, ranges, strict=True)}}
        with write_txn(self.db):
            if next(self.db.query("SELECT 1 FROM patients WHERE code = ?", (code,)), None):
                raise SessionStoreError(f"patient code: {code!r} already exists")
            self.db["patients"].insert(row)
        return self._get_patient(code)

    def _get_patient(self, code: str) -> Patient:
        code = v.patient_code(code)
        return Patient.from_row(_one(self.db, "SELECT * FROM patients WHERE code = ?", (code,),
                                     f"patient {code!r}"))

    @_locked
    def get_patient(self, code: str) -> Patient:
        return self._get_patient(code)

    @_locked
    def list_patients(self) -> list[Patient]:
        return [Patient.from_row(r) for r in self.db.query("SELECT * FROM patients ORDER BY code")]

    @_locked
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
            changes["notes"] = v.text("notes", notes, max_len=v.MAX_NOTES_LEN, required=False)
        before = next(self.db.query("SELECT * FROM patients WHERE id = ?", (old.id,)))
        audit = [{"patient_id": old.id, "field": k, "old_value": _audit_text(before[k]),
                  "new_value": _audit_text(val), "changed_by": changed_by,
                  "changed_at": changes["updated_at"]}
                 for k, val in changes.items() if k != "updated_at" and before[k] != val]
        if audit:
            with write_txn(self.db):
                self.db["patients"].update(old.id, changes)
                self.db["patient_changes"].insert_all(audit)
        return self._get_patient(old.code)

    @_locked
    def patient_changes(self, code: str) -> list[PatientChange]:
        """A patient's change history, oldest first."""
        patient = self._get_patient(code)
        return [PatientChange.from_row(r) for r in self.db.query(
            "SELECT * FROM patient_changes WHERE patient_id = ? ORDER BY id", (patient.id,))]

    # --- gloves and calibrations -------------------------------------------------------------

    @_locked
    def register_glove(self, identity: str, firmware_version: str) -> Glove:
        """Get or add a glove by identity (serial number, or "sim"); a new firmware version
        replaces the stored one (each session keeps the version it ran)."""
        identity = v.text("glove identity", identity)
        firmware = v.text("firmware_version", firmware_version)
        with write_txn(self.db):
            self.db.execute(
                "INSERT INTO gloves (identity, firmware_version, created_at) VALUES (?, ?, ?)"
                " ON CONFLICT (identity) DO UPDATE SET firmware_version = excluded.firmware_version",
                (identity, firmware, utc_now()))
        return self._get_glove(identity)

    def _get_glove(self, identity: str) -> Glove:
        identity = v.text("glove identity", identity)
        return Glove.from_row(_one(self.db, "SELECT * FROM gloves WHERE identity = ?",
                                   (identity,), f"glove {identity!r}"))

    @_locked
    def get_glove(self, identity: str) -> Glove:
        return self._get_glove(identity)

    @_locked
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
            cal_id = self.db["calibrations"].insert(row).last_pk
        return self._get_calibration(int(cal_id))

    def _get_calibration(self, calibration_id: int) -> Calibration:
        calibration_id = v.record_id("calibration id", calibration_id)
        return Calibration.from_row(_one(self.db, "SELECT * FROM calibrations WHERE id = ?",
                                         (calibration_id,), f"calibration {calibration_id}"))

    @_locked
    def get_calibration(self, calibration_id: int) -> Calibration:
        return self._get_calibration(calibration_id)

    @_locked
    def activate_calibration(self, calibration_id: int) -> Calibration:
        """Make an earlier calibration version the active one again (roll back)."""
        cal = self._get_calibration(calibration_id)
        with write_txn(self.db):
            self.db.execute("UPDATE calibrations SET active = 0 WHERE glove_id = ? AND kind = ?",
                            (cal.glove_id, cal.kind))
            self.db.execute("UPDATE calibrations SET active = 1 WHERE id = ?", (cal.id,))
        return self._get_calibration(cal.id)

    @_locked
    def active_calibrations(self, glove_identity: str) -> dict[str, Calibration]:
        """The active calibration of each kind a glove has, by kind."""
        glove = self._get_glove(glove_identity)
        rows = self.db.query("SELECT * FROM calibrations WHERE glove_id = ? AND active = 1"
                             " ORDER BY kind", (glove.id,))
        return {r["kind"]: Calibration.from_row(r) for r in rows}

    @_locked
    def calibration_history(self, glove_identity: str, kind: str | None = None
                            ) -> list[Calibration]:
        glove = self._get_glove(glove_identity)
        sql, params = "SELECT * FROM calibrations WHERE glove_id = ?", [glove.id]
        if kind is not None:
            sql += " AND kind = ?"
            params.append(v.choice("calibration kind", kind, CALIBRATION_KINDS))
        return [Calibration.from_row(r)
                for r in self.db.query(sql + " ORDER BY kind, version", params)]

    # --- sessions ------------------------------------------------------------------------

    @_locked
    def start_session(self, patient_code: str, glove_identity: str, *, operator: str,
                      device_kind: DeviceKind, calibration_ids: Sequence[int] | None = None,
                      notes: str = "") -> Session:
        """Open a session of a patient on a glove. The calibrations it uses are recorded:
        the given ids (which must belong to the glove), or else the glove's active ones."""
        patient = self._get_patient(patient_code)
        glove = self._get_glove(glove_identity)
        operator = v.text("operator", operator)
        kind = v.choice("device_kind", device_kind, DEVICE_KINDS)
        notes = v.text("notes", notes, max_len=v.MAX_NOTES_LEN, required=False)
        if calibration_ids is None:
            cal_ids = [r["id"] for r in self.db.query(
                "SELECT id FROM calibrations WHERE glove_id = ? AND active = 1", (glove.id,))]
        else:
            cal_ids = [v.record_id("calibration id", c) for c in calibration_ids]
            for c in cal_ids:
                if self._get_calibration(c).glove_id != glove.id:
                    raise v.fail("calibration id", f"{c} belongs to another glove")
        with write_txn(self.db):
            session_id = self.db["sessions"].insert({
                "patient_id": patient.id, "glove_id": glove.id, "operator": operator,
                "device_kind": kind, "firmware_version": glove.firmware_version,
                "notes": notes, "started_at": utc_now()}).last_pk
            self.db["session_calibrations"].insert_all(
                {"session_id": session_id, "calibration_id": c} for c in cal_ids)
        return self._get_session(int(session_id))

    def _get_session(self, session_id: int) -> Session:
        session_id = v.record_id("session id", session_id)
        return Session.from_row(_one(self.db, "SELECT * FROM sessions WHERE id = ?",
                                     (session_id,), f"session {session_id}"))

    @_locked
    def get_session(self, session_id: int) -> Session:
        return self._get_session(session_id)

    @_locked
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

    @_locked
    def session_calibrations(self, session_id: int) -> list[Calibration]:
        session = self._get_session(session_id)
        return [Calibration.from_row(r) for r in self.db.query(
            "SELECT c.* FROM calibrations c JOIN session_calibrations sc"
            " ON sc.calibration_id = c.id WHERE sc.session_id = ? ORDER BY c.kind", (session.id,))]

    # --- trials --------------------------------------------------------------------------

    @_locked
    def start_trial(self, session_id: int, grasp_type: str, object_name: str, *,
                    policy_name: str, policy_version: str, seed: int | None = None) -> Trial:
        """Open a trial (status running) in an open session; samples then go to
        `Recorder.record(trial.id, obs)` and the trial ends with `Recorder.end_trial`."""
        session = self._get_session(session_id)
        if session.ended_at is not None:
            raise SessionStoreError(f"session {session.id}: already ended")
        row = {"session_id": session.id,
               "grasp_type": v.choice("grasp_type", grasp_type, GRASP_TYPES),
               "object_name": v.text("object_name", object_name),
               "policy_name": v.text("policy_name", policy_name),
               "policy_version": v.text("policy_version", policy_version),
               "seed": None if seed is None else v.integer("seed", seed),
               "status": "running", "started_at": utc_now()}
        with write_txn(self.db):
            trial_id = self.db["trials"].insert(row).last_pk
        return self._get_trial(int(trial_id))

    def _get_trial(self, trial_id: int) -> Trial:
        trial_id = v.record_id("trial id", trial_id)
        return Trial.from_row(_one(self.db, "SELECT * FROM trials WHERE id = ?", (trial_id,),
                                   f"trial {trial_id}"))

    @_locked
    def get_trial(self, trial_id: int) -> Trial:
        return self._get_trial(trial_id)

    @_locked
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

    # --- events --------------------------------------------------------------------------

    @_locked
    def log_event(self, session_id: int, kind: str, detail: str = "", *,
                  trial_id: int | None = None, t_s: float | None = None,
                  faults: int | None = None) -> Event:
        """Record a safety stop, fault, operator action, lost link or note. From the control
        thread, use `Recorder.log_event`, which never blocks."""
        args = check_event(session_id, kind, detail, trial_id=trial_id, t_s=t_s, faults=faults)
        self._get_session(args[0])
        if args[3]["trial_id"] is not None:
            if self._get_trial(args[3]["trial_id"]).session_id != args[0]:
                raise v.fail("trial id", f"{args[3]['trial_id']} is not in session {args[0]}")
        with write_txn(self.db):
            event_id = insert_event(self.db, *args[:3], **args[3])
        return self._get_event(event_id)

    def _get_event(self, event_id: int) -> Event:
        event_id = v.record_id("event id", event_id)
        return Event.from_row(_one(self.db, "SELECT * FROM events WHERE id = ?", (event_id,),
                                   f"event {event_id}"))

    @_locked
    def acknowledge_event(self, event_id: int, by: str) -> Event:
        """A reviewer marks an event as seen."""
        event = self._get_event(event_id)
        with write_txn(self.db):
            self.db.execute("UPDATE events SET acknowledged = 1, acknowledged_by = ?,"
                            " acknowledged_at = ? WHERE id = ?",
                            (v.text("acknowledged_by", by), utc_now(), event.id))
        return self._get_event(event.id)

    @_locked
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


def _audit_text(value: Any) -> str | None:
    return None if value is None else repr(value) if isinstance(value, float) else str(value)


def check_trial_result(*, status: str, success: bool | None, peak_force_n: float | None,
                       peak_torque_nm: float | None, slip_m: float | None,
                       duration_s: float | None, stop_reason: str) -> dict[str, Any]:
    """Validate a trial's result; returns keyword arguments for `finish_trial`."""
    return {
        "status": v.choice("status", status, END_STATUSES),
        "success": v.optional_bool("success", success),
        "peak_force_n": v.optional_number("peak_force_n", peak_force_n),
        "peak_torque_nm": v.optional_number("peak_torque_nm", peak_torque_nm),
        "slip_m": v.optional_number("slip_m", slip_m, lo=0.0),
        "duration_s": v.optional_number("duration_s", duration_s, lo=0.0),
        "stop_reason": v.text("stop_reason", stop_reason, max_len=v.MAX_NOTES_LEN,
                              required=False)}


def check_event(session_id: int, kind: str, detail: str, *, trial_id: int | None,
                t_s: float | None, faults: int | None
                ) -> tuple[int, str, str, dict[str, Any]]:
    """Validate an event; returns the arguments for `insert_event`."""
    return (v.record_id("session id", session_id), v.choice("event kind", kind, EVENT_KINDS),
            v.text("detail", detail, max_len=v.MAX_NOTES_LEN, required=False),
            {"trial_id": None if trial_id is None else v.record_id("trial id", trial_id),
             "t_s": v.optional_number("t_s", t_s),
             "faults": None if faults is None else v.integer("faults", int(faults), lo=0)})
