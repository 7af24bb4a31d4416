"""The session store: patients, gloves, calibrations, patients' identified hands, sessions,
trials (with their divergence from a replay), exercise protocols, events, security events and
operator accounts in SQLite.

The queries live by concern in `sessions.store_patients`, `sessions.store_gloves`,
`sessions.store_hands`, `sessions.store_sessions`, `sessions.store_security`,
`sessions.store_protocols`, `sessions.store_divergence` and `sessions.store_operators`
(accounts); the connection and the writes the recorder shares in
`sessions.db`.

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
import os
import threading
from collections.abc import Iterator
from pathlib import Path

import sqlite_utils

from glove.limits import DeviceLimits, default_limits
from sessions.db import (
    BUSY_TIMEOUT_S,
    DEFAULT_DB_PATH,
    END_STATUSES,
    INTERRUPTED_REASON,
    PAGE_SIZE_BYTES,
    check_event,
    check_trial_result,
    connect,
    finish_trial,
    insert_event,
    recover_interrupted,
    utc_now,
    write_txn,
)
from sessions.errors import SchemaError
from sessions.schema import SCHEMA_VERSION, migrate, schema_version
from sessions.store_divergence import DivergenceQueries
from sessions.store_gloves import ERROR_UNITS, GloveQueries
from sessions.store_hands import HandQueries
from sessions.store_operators import OperatorQueries
from sessions.store_patients import PatientQueries
from sessions.store_protocols import ProtocolQueries
from sessions.store_security import SecurityQueries
from sessions.store_sessions import SessionQueries

try:  # POSIX advisory locks; elsewhere recovery runs only when asked for.
    import fcntl
except ImportError:  # pragma: no cover
    fcntl = None  # type: ignore[assignment]


class SessionStore(PatientQueries, GloveQueries, HandQueries, SessionQueries,
                   SecurityQueries, ProtocolQueries, DivergenceQueries, OperatorQueries):
    """Open (creating and migrating if needed) the session database at `path`.

    readonly: no migration, no recovery, no writes (for export and review tools).
    recover: mark trials left running by a dead process as interrupted (see module doc).
    limits: the glove's limits, which bound each patient's force limits (the packaged
    parameters' when None; give `limits_of(params)` for a custom parameter file).
    """

    def __init__(self, path: str | Path = DEFAULT_DB_PATH, *, readonly: bool = False,
                 recover: bool = True, limits: DeviceLimits | None = None) -> None:
        self.path = Path(path).expanduser()
        self.readonly = readonly
        self.limits = limits or default_limits()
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


__all__ = [
    "BUSY_TIMEOUT_S", "DEFAULT_DB_PATH", "END_STATUSES", "ERROR_UNITS", "INTERRUPTED_REASON",
    "PAGE_SIZE_BYTES", "SessionStore", "check_event",
    "check_trial_result", "connect", "finish_trial", "insert_event", "recover_interrupted",
    "utc_now", "write_txn",
]
