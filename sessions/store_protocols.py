"""The session store's exercise protocols: a therapist's prescription (repetitions, sets,
hold and rest for one grasp and object), each repetition a trial of its own, and how the run
ended. The app (`app.handlers.protocols`) runs them; review and the progress report read them.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any

from glove.grasps import GRASP_TYPES
from sessions import validate as v
from sessions.db import finish_protocol_run, insert_row, one_row, utc_now, write_txn
from sessions.errors import SessionStoreError
from sessions.schema import PROTOCOL_STATUSES
from sessions.store_base import StoreBase, locked

MAX_REPETITIONS = 100
MAX_SETS = 10
MIN_HOLD_S = 3.0
"""A repetition shorter than this ends before the glove has closed on the object (the
emulated glove needs about 2 s to close at its force limit)."""
MAX_HOLD_S = 60.0
MIN_REST_S = 1.0
"""Time for the hand to relax and the object to be put back between repetitions (the glove
itself is open when a repetition ends: the runner opens it before it reports)."""
MAX_REST_S = 600.0


@dataclass(frozen=True)
class ExerciseProtocol:
    """What the therapist prescribes for one grasp and object."""

    grasp_type: str
    object_name: str
    repetitions: int = 3
    sets: int = 1
    hold_s: float = 8.0
    rest_s: float = 5.0
    rest_between_sets_s: float = 30.0

    def checked(self) -> ExerciseProtocol:
        """This protocol, or SessionStoreError naming the first field out of range."""
        def count(field: str, value: Any, hi: int) -> int:
            n = v.integer(field, value, lo=1)
            if n > hi:
                raise v.fail(field, f"must be at most {hi}, got {n}")
            return n

        return ExerciseProtocol(
            v.choice("grasp_type", self.grasp_type, GRASP_TYPES),
            v.text("object_name", self.object_name),
            count("repetitions", self.repetitions, MAX_REPETITIONS),
            count("sets", self.sets, MAX_SETS),
            v.number("hold_s", self.hold_s, lo=MIN_HOLD_S, hi=MAX_HOLD_S),
            v.number("rest_s", self.rest_s, lo=MIN_REST_S, hi=MAX_REST_S),
            v.number("rest_between_sets_s", self.rest_between_sets_s, lo=MIN_REST_S,
                     hi=MAX_REST_S))

    @property
    def total(self) -> int:
        return self.repetitions * self.sets


@dataclass(frozen=True)
class Repetition:
    """One repetition of a run: its trial and how that trial ended."""

    trial_id: int
    set_number: int
    repetition: int
    status: str
    success: bool | None


@dataclass(frozen=True)
class ProtocolRun:
    id: int
    session_id: int
    protocol: ExerciseProtocol
    started_by: str
    started_at: str
    ended_at: str | None
    status: str
    end_reason: str | None
    repetitions: tuple[Repetition, ...]

    @property
    def completed(self) -> int:
        """Repetitions whose trial ran its course (held or not)."""
        return sum(r.status == "completed" for r in self.repetitions)


_SPEC_FIELDS = tuple(f.name for f in dataclasses.fields(ExerciseProtocol))


class ProtocolQueries(StoreBase):
    """Exercise protocol runs: start one, add its repetitions' trials, end it, read it."""

    @locked
    def start_protocol_run(self, session_id: int, protocol: ExerciseProtocol, *,
                           started_by: str) -> ProtocolRun:
        spec = protocol.checked()
        session = self._get_session(session_id)
        if session.ended_at is not None:
            raise SessionStoreError(f"session {session.id}: already ended")
        with write_txn(self.db):
            run_id = insert_row(self.db, "protocol_runs", {
                **dataclasses.asdict(spec), "session_id": session.id,
                "started_by": v.text("started_by", started_by), "started_at": utc_now(),
                "status": "running"})
        return self._protocol_run(run_id)

    @locked
    def add_repetition(self, run_id: int, trial_id: int, set_number: int,
                       repetition: int) -> ProtocolRun:
        """Record that `trial_id` is repetition `repetition` of set `set_number`."""
        run = self._protocol_run(run_id)
        if run.status != "running":
            raise v.fail("protocol run", f"run {run.id} has ended ({run.status})")
        trial = self._get_trial(trial_id)
        if trial.session_id != run.session_id:
            raise v.fail("trial", f"trial {trial.id} is not in the run's session "
                                  f"{run.session_id}")
        set_number = v.integer("set_number", set_number, lo=1)
        repetition = v.integer("repetition", repetition, lo=1)
        if set_number > run.protocol.sets or repetition > run.protocol.repetitions:
            raise v.fail("repetition", f"set {set_number}, repetition {repetition} lies outside "
                         f"the run's {run.protocol.sets} x {run.protocol.repetitions}")
        if any(r.trial_id == trial.id or (r.set_number, r.repetition) == (set_number,
                                                                          repetition)
               for r in run.repetitions) or list(self.db.query(
                "SELECT 1 FROM protocol_repetitions WHERE trial_id = ?", (trial.id,))):
            raise v.fail("repetition", f"trial {trial.id} or set {set_number}, repetition "
                         f"{repetition} is already a repetition")
        with write_txn(self.db):
            insert_row(self.db, "protocol_repetitions", {
                "trial_id": trial.id, "protocol_run_id": run.id, "set_number": set_number,
                "repetition": repetition})
        return self._protocol_run(run.id)

    @locked
    def end_protocol_run(self, run_id: int, status: str, reason: str = "") -> ProtocolRun:
        status = v.choice("status", status, PROTOCOL_STATUSES[1:])
        run = self._protocol_run(run_id)
        if run.status != "running":
            raise v.fail("protocol run", f"run {run.id} has ended ({run.status})")
        with write_txn(self.db):
            finish_protocol_run(self.db, run.id, status, reason)
        return self._protocol_run(run.id)

    @locked
    def protocol_run(self, run_id: int) -> ProtocolRun:
        return self._protocol_run(run_id)

    @locked
    def protocol_runs(self, session_id: int) -> list[ProtocolRun]:
        ids = [r["id"] for r in self.db.query(
            "SELECT id FROM protocol_runs WHERE session_id = ? ORDER BY id",
            (v.record_id("session id", session_id),))]
        return [self._protocol_run(i) for i in ids]

    def _protocol_run(self, run_id: int) -> ProtocolRun:
        run_id = v.record_id("protocol run id", run_id)
        row = one_row(self.db, "SELECT * FROM protocol_runs WHERE id = ?", (run_id,),
                      f"protocol run {run_id}")
        reps = tuple(Repetition(r["trial_id"], r["set_number"], r["repetition"], r["status"],
                                None if r["success"] is None else bool(r["success"]))
                     for r in self.db.query(
            "SELECT r.trial_id, r.set_number, r.repetition, t.status, t.success"
            " FROM protocol_repetitions r JOIN trials t ON t.id = r.trial_id"
            " WHERE r.protocol_run_id = ? ORDER BY r.set_number, r.repetition", (run_id,)))
        return ProtocolRun(row["id"], row["session_id"],
                           ExerciseProtocol(**{k: row[k] for k in _SPEC_FIELDS}),
                           row["started_by"], row["started_at"], row["ended_at"], row["status"],
                           row["end_reason"], reps)
