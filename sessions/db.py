"""The session database's connection and the writes the store and the recorder share.

`connect` opens SQLite the one way this project uses it (WAL, foreign keys, busy timeout);
`write_txn` is the write transaction; `insert_event`, `finish_trial` and
`recover_interrupted` are used by `SessionStore` and by the recorder's writer thread, which
owns a second connection; `check_trial_result` and `check_event` validate what they write.
"""

from __future__ import annotations

import contextlib
import datetime as dt
import os
import sqlite3
from collections.abc import Iterator, Sequence
from pathlib import Path
from typing import Any
from urllib.parse import quote

import sqlite_utils

from glove.device import ACTUATORS, ROTARY
from sessions import validate as v
from sessions.errors import NotFoundError, SessionStoreError
from sessions.private_files import private_dir, private_file
from sessions.schema import (
    EVENT_KINDS,
    PROTOCOL_STATUSES,
    SECURITY_EVENT_KINDS,
    US_PER_S,
    measured_col,
    schema_version,
)

DEFAULT_DB_PATH = Path(os.environ.get("EXOGLOVE_DB", "~/.local/share/exoglove/sessions.db"))
"""Where the app and the command line keep the session database (or $EXOGLOVE_DB)."""
BUSY_TIMEOUT_S = 10.0
PAGE_SIZE_BYTES = 16384
END_STATUSES = ("completed", "stopped", "interrupted")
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
        private_file(private_dir(path.parent) / path.name)   # 0600 (its WAL follows)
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


def one_row(db: sqlite_utils.Database, sql: str, params: Sequence[Any], what: str
            ) -> dict[str, Any]:
    """The query's first row; NotFoundError naming `what` when there is none."""
    row = next(db.query(sql, params), None)
    if row is None:
        raise NotFoundError(f"{what} not found")
    return row


def insert_row(db: sqlite_utils.Database, table: str, row: dict[str, Any]) -> int:
    """Insert one row and return its id."""
    pk = db.table(table).insert(row).last_pk
    if pk is None:
        raise SessionStoreError(f"{table}: the insert returned no id")
    return int(pk)


# --- writes shared by the store and the recorder's writer thread ---------------------------

def insert_event(db: sqlite_utils.Database, session_id: int | None, kind: str,
                 detail: str = "", *,
                 trial_id: int | None = None, t_s: float | None = None,
                 faults: int | None = None, operator: str | None = None) -> int:
    """Insert an event (an empty detail is stored as NULL); its id."""
    cur = db.execute(
        "INSERT INTO events (session_id, trial_id, t_s, kind, detail, faults, operator,"
        " created_at) VALUES (?, ?, ?, ?, ?, ?, ?, ?)",
        (session_id, trial_id, t_s, kind, detail or None, faults, operator, utc_now()))
    return int(cur.lastrowid or 0)


MAX_SOURCE_LEN = 80
MAX_DETAIL_LEN = 300


def check_security_event(kind: str, source: str, detail: str = ""
                         ) -> tuple[str, str | None, str | None, str]:
    """Validate a security event (kind, source, detail cut to their limits, created_at now);
    the arguments for `insert_security_event`."""
    return (v.choice("security event kind", kind, SECURITY_EVENT_KINDS),
            source[:MAX_SOURCE_LEN] or None, detail[:MAX_DETAIL_LEN] or None, utc_now())


def insert_security_event(db: sqlite_utils.Database, kind: str, source: str | None,
                          detail: str | None, created_at: str) -> int:
    """Insert a checked security event (`check_security_event`); its id."""
    cur = db.execute(
        "INSERT INTO security_events (kind, source, detail, created_at) VALUES (?, ?, ?, ?)",
        (kind, source, detail, created_at))
    return int(cur.lastrowid or 0)


def finish_protocol_run(db: sqlite_utils.Database, run_id: int, status: str,
                        reason: str = "") -> None:
    """Close a running protocol run (status checked against PROTOCOL_STATUSES' ends)."""
    status = v.choice("status", status, PROTOCOL_STATUSES[1:])
    cur = db.execute("UPDATE protocol_runs SET status = ?, end_reason = ?, ended_at = ?"
                     " WHERE id = ? AND status = 'running'",
                     (status, reason or None, utc_now(), v.record_id("protocol run id", run_id)))
    if cur.rowcount != 1:
        raise v.fail("protocol run", f"run {run_id} is not running (unknown, or ended)")


def _sample_summary(db: sqlite_utils.Database, trial_id: int) -> dict[str, Any]:
    linear = ", ".join(f"MAX({measured_col(a)})" for a in ACTUATORS[:ROTARY])
    row = db.execute(
        f"SELECT MAX({linear}), MAX({measured_col(ACTUATORS[ROTARY])}), MIN(t_us), MAX(t_us),"
        " COUNT(*) FROM samples WHERE trial_id = ?", (trial_id,)).fetchone()
    peak_f, peak_t, t0_us, t1_us, n = row
    return {"peak_force_n": peak_f, "peak_torque_nm": peak_t,
            "duration_s": (t1_us - t0_us) / US_PER_S if n else None, "n": n}


def finish_trial(db: sqlite_utils.Database, trial_id: int, *, status: str,
                 success: bool | None = None, peak_force_n: float | None = None,
                 peak_torque_nm: float | None = None, slip_m: float | None = None,
                 duration_s: float | None = None, stop_reason: str = "",
                 samples_dropped: int = 0, ended_at: str | None = None) -> None:
    """Close a running trial (ended_at: now unless given). Peak force, peak torque and
    duration not given are taken from its samples (largest measured digit force, thumb CMC
    torque, time span). An empty stop reason is stored as NULL."""
    summary = _sample_summary(db, trial_id)
    cur = db.execute(
        "UPDATE trials SET status = ?, success = ?, peak_force_n = ?, peak_torque_nm = ?,"
        " slip_m = ?, duration_s = ?, stop_reason = ?, samples_dropped = samples_dropped + ?,"
        " ended_at = ? WHERE id = ? AND status = 'running'",
        (status, None if success is None else int(success),
         summary["peak_force_n"] if peak_force_n is None else peak_force_n,
         summary["peak_torque_nm"] if peak_torque_nm is None else peak_torque_nm,
         slip_m, summary["duration_s"] if duration_s is None else duration_s,
         stop_reason or None, samples_dropped, ended_at or utc_now(), trial_id))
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
        db.execute("UPDATE protocol_runs SET status = 'interrupted', end_reason = ?,"
                   " ended_at = COALESCE((SELECT MAX(t.ended_at) FROM trials t"
                   "   JOIN protocol_repetitions r ON r.trial_id = t.id"
                   "   WHERE r.protocol_run_id = protocol_runs.id), started_at)"
                   " WHERE status = 'running'", (INTERRUPTED_REASON,))
    return [t["id"] for t in running]


def _iso_plus(iso: str, seconds: float) -> str:
    """An `utc_now()` timestamp plus some seconds, in the same format."""
    try:
        t = dt.datetime.strptime(iso, "%Y-%m-%dT%H:%M:%S.%fZ")
    except ValueError:
        return iso
    return (t + dt.timedelta(seconds=seconds)).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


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


def check_event(session_id: int | None, kind: str, detail: str, *, trial_id: int | None,
                t_s: float | None, faults: int | None, operator: str | None = None
                ) -> tuple[int | None, str, str, dict[str, Any]]:
    """Validate an event (session_id None: the station's own, outside any session, and then
    of no trial); returns the arguments for `insert_event`."""
    if session_id is None and trial_id is not None:
        raise v.fail("trial id", f"{trial_id} given for an event outside any session")
    return (None if session_id is None else v.record_id("session id", session_id),
            v.choice("event kind", kind, EVENT_KINDS),
            v.text("detail", detail, max_len=v.MAX_NOTES_LEN, required=False),
            {"trial_id": None if trial_id is None else v.record_id("trial id", trial_id),
             "t_s": v.optional_number("t_s", t_s),
             "faults": None if faults is None else v.integer("faults", int(faults), lo=0),
             "operator": None if operator is None else v.text("operator", operator)})
