"""What the session store's query groups share: the connection, its lock, the device limits
and the readers of single records by key."""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable
from typing import Any, Concatenate, ParamSpec, TypeVar

import sqlite_utils

from glove.limits import DeviceLimits
from sessions import validate as v
from sessions.db import one_row
from sessions.records import Calibration, Event, Glove, Patient, Session, Trial


class StoreBase:
    """The state every query group of `SessionStore` reads (set by its constructor)."""

    db: sqlite_utils.Database
    limits: DeviceLimits
    _lock: threading.RLock

    def _get_patient(self, code: str) -> Patient:
        code = v.patient_code(code)
        return Patient.from_row(one_row(self.db, "SELECT * FROM patients WHERE code = ?",
                                        (code,), f"patient {code!r}"))

    def _get_glove(self, identity: str) -> Glove:
        identity = v.text("glove identity", identity)
        return Glove.from_row(one_row(self.db, "SELECT * FROM gloves WHERE identity = ?",
                                      (identity,), f"glove {identity!r}"))

    def _get_calibration(self, calibration_id: int) -> Calibration:
        calibration_id = v.record_id("calibration id", calibration_id)
        return Calibration.from_row(one_row(self.db, "SELECT * FROM calibrations WHERE id = ?",
                                            (calibration_id,), f"calibration {calibration_id}"))

    def _get_hand_row(self, hand_id: int) -> dict[str, Any]:
        return one_row(self.db, "SELECT * FROM hand_identifications WHERE id = ?", (hand_id,),
                       f"hand identification {hand_id}")

    def _get_session(self, session_id: int) -> Session:
        session_id = v.record_id("session id", session_id)
        return Session.from_row(one_row(self.db, "SELECT * FROM sessions WHERE id = ?",
                                        (session_id,), f"session {session_id}"))

    def _get_trial(self, trial_id: int) -> Trial:
        trial_id = v.record_id("trial id", trial_id)
        return Trial.from_row(one_row(self.db, "SELECT * FROM trials WHERE id = ?", (trial_id,),
                                      f"trial {trial_id}"))

    def _get_event(self, event_id: int) -> Event:
        event_id = v.record_id("event id", event_id)
        return Event.from_row(one_row(self.db, "SELECT * FROM events WHERE id = ?", (event_id,),
                                      f"event {event_id}"))


_S = TypeVar("_S", bound=StoreBase)
_P = ParamSpec("_P")
_R = TypeVar("_R")


def locked(fn: Callable[Concatenate[_S, _P], _R]) -> Callable[Concatenate[_S, _P], _R]:
    """Run the method under the store's lock (one connection, many threads)."""
    @functools.wraps(fn)
    def wrapper(self: _S, *args: _P.args, **kwargs: _P.kwargs) -> _R:
        with self._lock:
            return fn(self, *args, **kwargs)
    return wrapper
