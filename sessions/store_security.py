"""The session store's security log: requests the web front door refused, failed access
codes and forged GUI messages (app/web_guard.py, app/access.py, app/handlers/clients.py).

Kept apart from `events`, which belong to a patient's session: an attack comes before any
session exists. Rows are only ever added; the app bounds how many it writes per minute.
From the control thread, use `Recorder.log_security_event`, which never blocks on a
database another program holds."""

from __future__ import annotations

from sessions import validate as v
from sessions.db import check_security_event, insert_security_event, write_txn
from sessions.records import SecurityEvent
from sessions.schema import SECURITY_EVENT_KINDS
from sessions.store_base import StoreBase, locked


class SecurityQueries(StoreBase):
    """Security events: add one, list them."""

    @locked
    def log_security_event(self, kind: str, source: str, detail: str = "") -> SecurityEvent:
        """Store what was refused and from where; `detail` is cut to `db.MAX_DETAIL_LEN`."""
        args = check_security_event(kind, source, detail)
        with write_txn(self.db):
            event_id = insert_security_event(self.db, *args)
        return SecurityEvent.from_row(next(self.db.query(
            "SELECT * FROM security_events WHERE id = ?", (event_id,))))

    @locked
    def security_events(self, kind: str | None = None) -> list[SecurityEvent]:
        """All security events (of one kind if given), oldest first."""
        if kind is None:
            rows = self.db.query("SELECT * FROM security_events ORDER BY id")
        else:
            kind = v.choice("security event kind", kind, SECURITY_EVENT_KINDS)
            rows = self.db.query("SELECT * FROM security_events WHERE kind = ? ORDER BY id",
                                 (kind,))
        return [SecurityEvent.from_row(r) for r in rows]
