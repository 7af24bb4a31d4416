"""The crash-safe recorder: one writer thread, fed by a queue, batches samples into SQLite.

    store = SessionStore(path)
    with Recorder(store) as rec:
        trial = rec.start_trial(session.id, "cylinder", "water bottle",
                                policy_name="ddpg", policy_version="1.0")
        for obs in ...:                       # the 10-100 Hz control thread
            rec.record(trial.id, obs, command=cmd)   # never blocks
        rec.end_trial(trial.id, status="completed", success=True).result()

Durability: the writer commits at least every `flush_interval_s` (0.25 s by default) and at
every trial end, so a crash or `kill -9` loses at most the samples of the last interval
(WAL with synchronous=NORMAL keeps every commit through a process kill; pass
synchronous="FULL" to keep them through power loss too). The next `SessionStore` opened on
the file marks the trial `interrupted`.

Queue policy: `record` only appends to an unbounded queue, but at most `max_pending`
samples may wait (20,000 by default: 200 s at 100 Hz). Past that the writer is stalled and
`record` drops the sample and returns False; nothing is lost silently: drops are counted
(`stats`), logged (first drop, then at most once a second) and written to the trial's
`samples_dropped` column and a `samples_dropped` event when it ends. Should the writer
thread itself fail, it logs the error and every later sample is dropped the same way (the
control loop is never interrupted). Events and trial ends are never dropped.
"""

from __future__ import annotations

import itertools
import logging
import queue
import threading
import time
from collections import defaultdict
from concurrent.futures import Future
from dataclasses import dataclass
from typing import Any

import sqlite_utils

from glove.device import Command, Mode, Observation
from sessions import validate as v
from sessions.db import (
    check_event,
    check_security_event,
    check_trial_result,
    connect,
    finish_protocol_run,
    finish_trial,
    insert_event,
    insert_security_event,
    write_txn,
)
from sessions.errors import SessionStoreError
from sessions.records import Trial
from sessions.schema import PROTOCOL_STATUSES, SAMPLE_COLUMNS, to_us
from sessions.store import SessionStore

log = logging.getLogger(__name__)

_ROW_PLACEHOLDERS = f"({', '.join('?' * (len(SAMPLE_COLUMNS) + 1))})"
INSERT_SAMPLE_SQL = (f"INSERT INTO samples (trial_id, {', '.join(SAMPLE_COLUMNS)}) "
                     f"VALUES {_ROW_PLACEHOLDERS}")
# Rows per INSERT statement in batches: fewer statement steps (about 20 % faster here);
# 16 x 42 parameters stays far below SQLite's limit of 32,766.
ROWS_PER_STATEMENT = 16
INSERT_SAMPLES_SQL = (f"INSERT INTO samples (trial_id, {', '.join(SAMPLE_COLUMNS)}) "
                      f"VALUES {', '.join([_ROW_PLACEHOLDERS] * ROWS_PER_STATEMENT)}")
_NONE6: tuple[None, ...] = (None,) * 6
_FORCE = Mode.FORCE
_POSITION = Mode.POSITION


def sample_row(trial_id: int, obs: Observation, command: Command | None = None,
               t0_us: int = 0) -> tuple[Any, ...]:
    """One samples row in SAMPLE_COLUMNS order. t_us is the device time in whole
    microseconds less `t0_us` (the trial's first sample). Planned force and mode come from
    `command`, else `obs.commanded`; planned force is NULL for actuators not in FORCE mode,
    planned position NULL for those not in POSITION mode.

    Modes and faults stay IntEnum/IntFlag: sqlite3 binds them as integers.
    """
    cmd = obs.commanded if command is None else command
    t_us = to_us(obs.time_s) - t0_us
    if cmd is None:
        return (trial_id, t_us, *obs.position, *_NONE6, *obs.force, *obs.speed,
                *_NONE6, *obs.fingertip_force_n, obs.faults, *_NONE6)
    sps = cmd.setpoints
    return (trial_id, t_us, *obs.position,
            *[sp.value if sp.mode is _FORCE else None for sp in sps], *obs.force, *obs.speed,
            *[sp.mode for sp in sps], *obs.fingertip_force_n, obs.faults,
            *[sp.value if sp.mode is _POSITION else None for sp in sps])


@dataclass(frozen=True)
class RecorderStats:
    """recorded = written + dropped + failed + pending, always."""

    recorded: int   # samples handed to `record`
    written: int    # committed to the database
    dropped: int    # refused because max_pending samples were waiting
    failed: int     # the database refused them (logged with the error)
    pending: int    # queued, not yet committed
    commits: int


@dataclass(frozen=True)
class _Event:
    args: tuple[int | None, str, str, dict[str, Any]]


@dataclass(frozen=True)
class _SecurityEvent:
    args: tuple[str, str | None, str | None, str]


@dataclass(frozen=True)
class _TrialOrigin:
    """The device clock at a trial's first sample, which its samples' t_us count from."""

    trial_id: int
    device_t0_us: int


@dataclass(frozen=True)
class _EndTrial:
    trial_id: int
    result: dict[str, Any]
    future: Future[Trial]
    dropped: int = 0
    """Samples of the trial the queue refused (all of them are recorded before its end)."""


@dataclass(frozen=True)
class _EndProtocol:
    run_id: int
    status: str
    reason: str
    future: Future[None]


@dataclass(frozen=True)
class _Flush:
    done: threading.Event


@dataclass(frozen=True)
class _Retry:
    """A batch the database refused, kept to commit again (`Recorder._commit`)."""

    rows: list[tuple[Any, ...]]
    controls: list[Any]
    since: float
    """`time.monotonic()` of its first refusal."""


RETRY_FOR_S = 60.0
"""How long a batch the database refused is tried again before its rows, events and trial
ends are counted lost (a lock held by a long read, a disk being freed)."""


_STOP = object()
CLOSED_REASON = "the recorder was closed while the trial was open"


class Recorder:
    """Single writer of samples (and control-thread events) to a store's database file."""

    def __init__(self, store: SessionStore, *, flush_interval_s: float = 0.25,
                 max_pending: int = 20_000, max_batch: int = 10_000,
                 synchronous: str = "NORMAL") -> None:
        if store.readonly:
            raise SessionStoreError("recorder: the store was opened read-only")
        self.store = store
        self.flush_interval_s = v.number("flush_interval_s", flush_interval_s, lo=0.0,
                                         hi=0.5, lo_open=True)
        self.max_pending = v.integer("max_pending", max_pending, lo=1)
        self.max_batch = v.integer("max_batch", max_batch, lo=1)
        self._synchronous = v.choice("synchronous", synchronous, ("NORMAL", "FULL"))
        self._queue: queue.SimpleQueue[Any] = queue.SimpleQueue()
        self._open_trials: set[int] = set()
        self._t0_us: dict[int, int] = {}   # open trial -> device time of its first sample
        self._known_sessions: set[int] = set()
        self._count = itertools.count(1)
        self._recorded = 0
        self._taken = 0       # written by the writer thread only
        self._retry: _Retry | None = None   # the writer thread's only
        self._written = 0
        self._failed = 0
        self._commits = 0
        self._drop_lock = threading.Lock()
        self._dropped: defaultdict[int, int] = defaultdict(int)
        self._dropped_total = 0
        self._last_drop_log = 0.0
        self._thread = threading.Thread(target=self._run, name="exoglove-recorder", daemon=True)
        self._ready = threading.Event()
        self._wake = threading.Event()
        self._error: BaseException | None = None
        self._closed = False
        self._writer_failed = False
        self._thread.start()
        self._ready.wait()
        if self._error is not None:
            raise self._error

    # --- caller side (any thread) ------------------------------------------------------

    def start_trial(self, session_id: int, grasp_type: str, object_name: str, *,
                    policy_name: str, policy_version: str, seed: int | None = None,
                    hand_id: int | None = None, operator: str | None = None) -> Trial:
        """Open a trial (see `SessionStore.start_trial`) that `record` accepts samples for."""
        trial = self.store.start_trial(session_id, grasp_type, object_name,
                                       policy_name=policy_name, policy_version=policy_version,
                                       seed=seed, hand_id=hand_id, operator=operator)
        self._open_trials.add(trial.id)
        self._known_sessions.add(trial.session_id)
        return trial

    def record(self, trial_id: int, obs: Observation, command: Command | None = None) -> bool:
        """Queue one observation of an open trial. Never blocks; False if it was dropped.

        command: the command planned for this observation (the policy's output after the
        safety limits), stored as planned force and mode; defaults to `obs.commanded`.
        """
        if trial_id not in self._open_trials:
            raise SessionStoreError(f"trial id: {trial_id!r} is not open in this recorder "
                                    "(start it with Recorder.start_trial)")
        if not isinstance(obs, Observation):
            raise v.fail("obs", f"must be an Observation, got {type(obs).__name__}")
        if command is not None and not isinstance(command, Command):
            raise v.fail("command", f"must be a Command, got {type(command).__name__}")
        if self._closed:
            raise SessionStoreError("recorder: closed")
        t0_us = self._t0_us.get(trial_id)
        if t0_us is None:  # the first sample: trial time 0 (queued even if it is dropped)
            t0_us = self._t0_us[trial_id] = to_us(obs.time_s)
            self._queue.put(_TrialOrigin(trial_id, t0_us))
        n = next(self._count)
        self._recorded = n
        if self._writer_failed or n - self._taken - self._dropped_total > self.max_pending:
            self._drop(trial_id)
            return False
        # Converted here, not in the writer: 2 µs of the caller's 10-100 ms period, and the
        # writer thread keeps its time for SQLite (which runs without the GIL).
        self._queue.put(sample_row(trial_id, obs, command, t0_us))
        return True

    def log_event(self, session_id: int | None, kind: str, detail: str = "", *,
                  trial_id: int | None = None, t_s: float | None = None,
                  faults: int | None = None, operator: str | None = None) -> None:
        """Queue an event (safety stop, fault, ...); written with the next commit. Never
        dropped; blocks only the first time a session is named that no trial of this
        recorder belongs to (one read, to refuse unknown sessions here, not in the writer)."""
        args = check_event(session_id, kind, detail, trial_id=trial_id, t_s=t_s, faults=faults,
                           operator=operator)
        if args[0] is not None and args[0] not in self._known_sessions:
            self.store.get_session(args[0])
            self._known_sessions.add(args[0])
        self._queue.put(_Event(args))

    def log_security_event(self, kind: str, source: str, detail: str = "") -> None:
        """Queue a security event (`SessionStore.log_security_event`), stamped now; written
        with the next commit, never dropped, never blocking."""
        self._queue.put(_SecurityEvent(check_security_event(kind, source, detail)))

    def end_trial(self, trial_id: int, *, status: str, success: bool | None = None,
                  peak_force_n: float | None = None, peak_torque_nm: float | None = None,
                  slip_m: float | None = None, duration_s: float | None = None,
                  stop_reason: str = "") -> Future[Trial]:
        """Close a trial after all its queued samples are committed. Returns a future of the
        closed trial (call `.result()` to wait). Peak force and duration not given are taken
        from the samples."""
        result = check_trial_result(status=status, success=success, peak_force_n=peak_force_n,
                                    peak_torque_nm=peak_torque_nm, slip_m=slip_m,
                                    duration_s=duration_s, stop_reason=stop_reason)
        if trial_id not in self._open_trials:
            raise SessionStoreError(f"trial id: {trial_id!r} is not open in this recorder")
        self._open_trials.discard(trial_id)
        self._t0_us.pop(trial_id, None)
        future: Future[Trial] = Future()
        self._queue.put(_EndTrial(trial_id, result, future, self._take_drops(trial_id)))
        self._wake.set()
        return future

    def end_protocol_run(self, run_id: int, status: str, reason: str = "") -> Future[None]:
        """Close a protocol run after everything queued before (its last trial's end): never
        blocks on a database another program holds; the future fails if it was not taken
        (refused, or the database refused writes for `RETRY_FOR_S`)."""
        v.choice("status", status, PROTOCOL_STATUSES[1:])
        future: Future[None] = Future()
        self._queue.put(_EndProtocol(v.record_id("protocol run id", run_id), status, reason,
                                     future))
        self._wake.set()
        return future

    def flush(self, timeout_s: float | None = 10.0) -> None:
        """Block until everything queued before this call is committed."""
        done = threading.Event()
        self._queue.put(_Flush(done))
        self._wake.set()
        if not done.wait(timeout_s):
            raise TimeoutError(f"recorder did not flush within {timeout_s} s")

    @property
    def stats(self) -> RecorderStats:
        recorded, written, dropped, failed = (self._recorded, self._written,
                                              self._dropped_total, self._failed)
        return RecorderStats(recorded=recorded, written=written, dropped=dropped, failed=failed,
                             pending=recorded - written - dropped - failed,
                             commits=self._commits)

    def close(self, timeout_s: float = 30.0) -> None:
        """Commit what is queued, mark trials still open as `interrupted` and stop the
        writer."""
        if self._closed:
            return
        for trial_id in sorted(self._open_trials):
            log.warning("recorder closed with trial %d open: marked interrupted", trial_id)
            self.end_trial(trial_id, status="interrupted", stop_reason=CLOSED_REASON)
        self._closed = True
        if self._thread.is_alive():
            self._queue.put(_STOP)
            self._wake.set()
            self._thread.join(timeout_s)

    def __enter__(self) -> Recorder:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _drop(self, trial_id: int) -> None:
        with self._drop_lock:
            self._dropped[trial_id] += 1
            self._dropped_total += 1
            now = time.monotonic()
            if self._dropped_total == 1 or now - self._last_drop_log >= 1.0:
                self._last_drop_log = now
                log.warning("recorder queue full (%d samples waiting): dropped sample of trial "
                            "%d (%d dropped in all)", self.max_pending, trial_id,
                            self._dropped_total)

    def _take_drops(self, trial_id: int) -> int:
        with self._drop_lock:
            return self._dropped.pop(trial_id, 0)

    # --- writer thread -----------------------------------------------------------------

    def _run(self) -> None:
        try:
            db = connect(self.store.path, synchronous=self._synchronous)
        except BaseException as exc:  # reported to the constructor
            self._error = exc
            self._ready.set()
            return
        self._ready.set()
        try:
            self._loop(db)
        except BaseException:
            log.exception("recorder writer thread failed; samples are now dropped and counted")
            self._writer_failed = True
            raise
        finally:
            db.conn.close()

    def _loop(self, db: sqlite_utils.Database) -> None:
        """Sleep until the next flush (or a trial end, flush or stop wakes it), drain the
        queue, commit. Samples alone never wake the writer: 4 wake-ups a second, not 100."""
        rows: list[tuple[Any, ...]] = []
        controls: list[Any] = []
        get = self._queue.get
        next_flush = time.monotonic() + self.flush_interval_s
        stop = False
        while not stop:
            wait = next_flush - time.monotonic()
            if wait > 0:
                self._wake.wait(wait)
                self._wake.clear()
            while True:
                try:
                    item = get(block=False)
                except queue.Empty:
                    break
                if type(item) is tuple:
                    rows.append(item)
                    if len(rows) < self.max_batch:
                        continue
                elif item is _STOP:
                    stop = True
                    break
                else:
                    controls.append(item)
                    if isinstance(item, _Event | _SecurityEvent | _TrialOrigin):
                        continue
                # A full batch, a trial end or a flush request: commit now.
                self._commit(db, rows, controls)
                rows, controls = [], []
            if stop or time.monotonic() >= next_flush:
                self._commit(db, rows, controls, final=stop)
                rows, controls = [], []
                next_flush = time.monotonic() + self.flush_interval_s

    def _commit(self, db: sqlite_utils.Database, rows: list[tuple[Any, ...]],
                controls: list[Any], final: bool = False) -> None:
        """One transaction: the samples, then events and trial ends in queue order. A batch
        the database refused as a whole (locked past its busy timeout, disk full, an I/O
        error) is tried again with the next commit, for up to `RETRY_FOR_S`: a safety
        stop's event and a trial's end are what a clinic must keep. `final`: the last
        commit (closing), tried once more at most."""
        self._taken += len(rows)
        if self._retry is not None:
            rows, controls = self._retry.rows + rows, self._retry.controls + controls
        if not rows and not controls:
            return
        ends: list[tuple[_EndTrial, int]] = []
        try:
            with write_txn(db):
                written = self._insert_rows(db, rows)
                for item in controls:
                    if isinstance(item, _Event):
                        self._insert_event(db, item)
                    elif isinstance(item, _SecurityEvent):
                        insert_security_event(db, *item.args)
                    elif isinstance(item, _TrialOrigin):
                        db.execute("UPDATE trials SET device_t0_us = ? WHERE id = ?",
                                   (item.device_t0_us, item.trial_id))
                    elif isinstance(item, _EndTrial):
                        ends.append((item, self._end_trial(db, item)))
                    elif isinstance(item, _EndProtocol):
                        self._end_protocol(db, item)
                    # _Flush needs nothing but this commit.
        except BaseException as exc:  # the batch as a whole failed: say so, keep running
            since = self._retry.since if self._retry is not None else time.monotonic()
            if not final and time.monotonic() - since < RETRY_FOR_S:
                if self._retry is None:
                    log.exception("recorder commit failed; %d samples and %d events and "
                                  "trial ends kept to try again", len(rows), len(controls))
                self._retry = _Retry(rows, [c for c in controls
                                            if not isinstance(c, _Flush)], since)
                for item in controls:
                    if isinstance(item, _Flush):
                        item.done.set()
                return
            log.exception("recorder commit failed for %.0f s; %d samples and %d events and "
                          "trial ends lost", time.monotonic() - since, len(rows), len(controls))
            self._retry = None
            self._failed += len(rows)
            for item in controls:
                if isinstance(item, _EndTrial | _EndProtocol) and not item.future.done():
                    item.future.set_exception(exc)
            written = 0
        else:
            if self._retry is not None:
                log.warning("recorder: the commit kept since %.1f s ago went through",
                            time.monotonic() - self._retry.since)
            self._retry = None
            self._commits += 1
        self._written += written
        for item, _ in ends:
            if not item.future.done():
                item.future.set_result(Trial.from_row(next(db.query(
                    "SELECT * FROM trials WHERE id = ?", (item.trial_id,)))))
        for item in controls:
            if isinstance(item, _Flush):
                item.done.set()
            elif isinstance(item, _EndProtocol) and not item.future.done():
                item.future.set_result(None)

    def _end_protocol(self, db: sqlite_utils.Database, item: _EndProtocol) -> None:
        """Close the run inside a savepoint: a refusal fails its future, not the batch."""
        db.conn.execute("SAVEPOINT protocol_end")
        try:
            finish_protocol_run(db, item.run_id, item.status, item.reason)
            db.conn.execute("RELEASE protocol_end")
        except Exception as exc:
            db.conn.execute("ROLLBACK TO protocol_end")
            db.conn.execute("RELEASE protocol_end")
            log.error("recorder: the end of protocol run %s refused: %s", item.run_id, exc)
            if not item.future.done():
                item.future.set_exception(exc)

    def _insert_rows(self, db: sqlite_utils.Database, rows: list[tuple[Any, ...]]) -> int:
        if not rows:
            return 0
        db.conn.execute("SAVEPOINT samples")
        try:
            full = len(rows) - len(rows) % ROWS_PER_STATEMENT
            k = ROWS_PER_STATEMENT
            db.conn.executemany(INSERT_SAMPLES_SQL, (
                tuple(itertools.chain.from_iterable(rows[i:i + k])) for i in range(0, full, k)))
            db.conn.executemany(INSERT_SAMPLE_SQL, rows[full:])
            db.conn.execute("RELEASE samples")
            return len(rows)
        except Exception as exc:
            db.conn.execute("ROLLBACK TO samples")
            db.conn.execute("RELEASE samples")
            log.warning("recorder batch refused (%s); inserting row by row", exc)
        written = 0
        for row in rows:  # keep every row the database accepts
            try:
                db.conn.execute(INSERT_SAMPLE_SQL, row)
                written += 1
            except Exception as exc:
                self._failed += 1
                log.error("recorder: sample of trial %r refused: %s", row[0], exc)
        return written

    def _insert_event(self, db: sqlite_utils.Database, item: _Event) -> None:
        session_id, kind, detail, kw = item.args
        db.conn.execute("SAVEPOINT event")
        try:
            insert_event(db, session_id, kind, detail, **kw)
            db.conn.execute("RELEASE event")
        except Exception as exc:
            db.conn.execute("ROLLBACK TO event")
            db.conn.execute("RELEASE event")
            log.error("recorder: event %s of session %s refused: %s (%s)", kind, session_id,
                      exc, detail)

    def _end_trial(self, db: sqlite_utils.Database, item: _EndTrial) -> int:
        """Close the trial inside a savepoint: a refusal fails its future, not the batch."""
        dropped = item.dropped
        db.conn.execute("SAVEPOINT end_trial")
        try:
            self._close_trial(db, item, dropped)
            db.conn.execute("RELEASE end_trial")
        except Exception as exc:
            db.conn.execute("ROLLBACK TO end_trial")
            db.conn.execute("RELEASE end_trial")
            item.future.set_exception(exc)
        return dropped

    def _close_trial(self, db: sqlite_utils.Database, item: _EndTrial, dropped: int) -> None:
        if dropped:
            session_id = next(db.query("SELECT session_id FROM trials WHERE id = ?",
                                       (item.trial_id,)))["session_id"]
            insert_event(db, session_id, "samples_dropped",
                         f"{dropped} samples dropped: recorder queue full "
                         f"(max_pending={self.max_pending})", trial_id=item.trial_id)
        finish_trial(db, item.trial_id, samples_dropped=dropped, **item.result)
