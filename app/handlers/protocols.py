"""Exercise protocols on the glove: repetitions and sets of one grasp, each repetition a
trial of its own, rests between them, progress in every browser.

A protocol runs on the app's loop: a repetition starts as a glove trial (`Trials`), recorded
as the run's repetition before the glove moves; its end (`on_trial_ended`) starts the rest,
and the tick starts the next repetition when the rest is over (timed on the monotonic clock:
a wall-clock jump neither cuts a rest short nor stretches it). Stop ends the protocol as well
as the grasp: every stop sets `halt` (app/handlers/stop.py) with its reason before anything
is queued, so a rest that ends while that press waits in the queue cannot start another
repetition, and the end names what stopped it (the operator, the browser in control leaving,
a sign-out, the station's shutdown). A repetition that ends early (Stop, a safety stop, a
fault, a lost glove) ends the protocol; the repetitions done stay recorded.

A database that refuses a write never leaves a protocol half under way: a repetition whose
trial or record it refuses is not started and the protocol ends, with an alarm; an end it
refuses is shown at once and written when it takes writes again.
"""

from __future__ import annotations

import logging
import math
import sqlite3
import time
from concurrent.futures import Future
from dataclasses import dataclass, replace

from app import requests as rq
from app.core import AppCore
from app.handlers.patients import Sessions
from app.handlers.stop import BY_OPERATOR, Halt
from app.handlers.trials import Trials
from app.state import ProtocolStatus, Source
from app.words import object_words, result_stop_words
from policy.runner import TrialResult
from sessions.errors import SessionStoreError
from sessions.store_protocols import ExerciseProtocol

log = logging.getLogger(__name__)

STORE_ERRORS = (SessionStoreError, sqlite3.Error)
"""What a store write raises when it does not take the write."""
END_WAIT_S = 10.0
"""A protocol's end the database has not taken this long after it raises an alarm (the
recorder keeps it and tries again; the loop never waits on it)."""
BY_SHUTDOWN = "because the station was shut down"

FIELD_WORDS = {"repetitions": "Repetitions", "sets": "Sets", "hold_s": "Hold (s)",
               "rest_s": "Rest (s)", "rest_between_sets_s": "Rest between sets (s)"}
"""The protocol form's labels, for a refusal that names the field the therapist typed in."""

NOT_STARTED_WORDS = ("Protocol not started: the database did not take it (busy or full). "
                     "Try again in a moment; if it goes on, tell the engineer.")
NOT_RECORDED_ALARM = ("The exercise protocol ended: the database did not take the next "
                      "repetition's record (busy or full), so the glove did not move. Tell "
                      "the engineer.")
UNREADABLE_WORDS = ("The database could not be read (busy or full), so the glove did not "
                    "move.")
END_UNSAVED_ALARM = ("The end of the exercise protocol could not be saved to the database yet "
                     "(busy or full); the station keeps trying. Tell the engineer.")
END_LOST_ALARM = ("The end of the exercise protocol could not be saved to the database; "
                  "Review will show the protocol as interrupted. Tell the engineer.")


def refusal_words(exc: SessionStoreError) -> str:
    """A store's validation error ("hold_s: must be >= 3.0, got 1.0") with the form's label."""
    text = str(exc)
    for field, label in FIELD_WORDS.items():
        if text.startswith(f"{field}:"):
            return f"{label}{text[len(field):]}"
    return text


def _which(st: ProtocolStatus) -> str:
    """The repetition, as said: "repetition 2" (one set) or "repetition 2 of set 3"."""
    return f"repetition {st.repetition}" + (f" of set {st.set_number}" if st.sets > 1 else "")


def _where(st: ProtocolStatus) -> str:
    """Where a protocol under way stands: "during the rest before repetition 2" or "in
    repetition 2"."""
    return ("during the rest before " if st.phase == "resting" else "in ") + _which(st)


class Protocols:
    def __init__(self, core: AppCore, trials: Trials, sessions: Sessions) -> None:
        self._core = core
        self._trials = trials
        self._sessions = sessions
        self._spec: ExerciseProtocol | None = None
        self._trial_id: int | None = None       # the repetition under way
        self._asked_at = 0.0                    # when the running protocol was asked for
        self.halt = Halt()                      # set by every stop, from any thread
        self.started = 0                        # repetitions started since the app began
        self._ends: list[_PendingEnd] = []     # ends queued to the recorder, not yet taken
        trials.ended_listeners.append(self.on_trial_ended)

    @property
    def status(self) -> ProtocolStatus:
        return self._core.state.protocol

    def on_start(self, req: rq.StartProtocol) -> None:
        core = self._core
        if not core.needs_control(req):
            return
        if self.status.active:
            core.set(message="A protocol is already running.")
            return
        try:
            spec = ExerciseProtocol(req.grasp, req.object_name, req.repetitions, req.sets,
                                    req.hold_s, req.rest_s, req.rest_between_sets_s).checked()
        except SessionStoreError as exc:
            core.set(message=f"Protocol not started: {refusal_words(exc)}")
            return
        problem = self._trials.stopped_problem(req) or self._trials.glove_problem(
            spec.grasp_type, spec.object_name, req.confirmed)
        if problem:
            core.set(message=f"Protocol not started: {problem}")
            return
        self.halt.clear()
        try:
            sid = self._sessions.ensure("glove")
            run = core.store.start_protocol_run(sid, spec, started_by=core.actor(req.client_id))
        except STORE_ERRORS:
            log.exception("protocol not started: the store refused it")
            core.set(message=NOT_STARTED_WORDS)
            return
        core.log_event("operator_action", f"protocol {run.id} started: {spec.repetitions} "
                       f"repetitions x {spec.sets} sets of {spec.grasp_type} / "
                       f"{spec.object_name}, hold {spec.hold_s:g} s, rest {spec.rest_s:g} s")
        self._spec = spec
        self._asked_at = req.made_at
        core.set(protocol=ProtocolStatus("grasping", run.id, spec.grasp_type, spec.object_name,
                                         1, 1, spec.sets, spec.repetitions))
        self._start_repetition()

    def _start_repetition(self) -> None:
        """Start the repetition the status names. Its trial is recorded as the run's
        repetition before the glove moves; a store refusing either ends the protocol
        (retrying would start the grasp late and unannounced)."""
        core, spec, st = self._core, self._spec, self.status
        assert spec is not None and st.run_id is not None
        try:
            self._trial_id = self._trials.start_on_glove(
                spec.grasp_type, spec.object_name, spec.hold_s, asked_at=self._asked_at,
                opened=self._record_repetition)
        except STORE_ERRORS:
            log.exception("protocol %s: %s not started", st.run_id, _which(st))
            self._end("stopped", f"Ended before {_which(st)}: the database did not take its "
                                 "record (busy or full), so the glove did not move.", st.done)
            core.raise_alarm(NOT_RECORDED_ALARM, detail=f"protocol {st.run_id}")
            return
        self.started += 1
        core.set(protocol=replace(self.status, phase="grasping"))

    def _record_repetition(self, trial_id: int) -> None:
        """Store `trial_id` as the repetition under way (before its glove moves)."""
        st = self.status
        assert st.run_id is not None
        self._core.store.add_repetition(st.run_id, trial_id, st.set_number, st.repetition)

    def on_trial_ended(self, source: Source, result: TrialResult) -> None:
        """A repetition's trial ended: rest before the next, or end the protocol. One that
        ran its course counts as done, a Stop as it ended included (as the store has it)."""
        st, spec = self.status, self._spec
        if source != "glove" or st.phase != "grasping" or result.trial != self._trial_id \
                or spec is None:
            return
        self._trial_id = None
        ran = result.status == "completed"
        done = st.done + ran
        if not ran or self.halt.is_set():
            when = "after" if ran else "in"
            self._end("stopped", f"Ended {when} {_which(st)}: {self._why(result)}", done)
            return
        if st.repetition < spec.repetitions:
            nxt, set_number, rest = st.repetition + 1, st.set_number, spec.rest_s
        elif st.set_number < spec.sets:
            nxt, set_number, rest = 1, st.set_number + 1, spec.rest_between_sets_s
        else:
            self._end("completed", "All repetitions done.", done)
            return
        self._core.set(protocol=replace(st, phase="resting", done=done, repetition=nxt,
                                        set_number=set_number,
                                        resume_at=time.monotonic() + rest,
                                        rest_left_s=math.ceil(rest)))

    def _why(self, result: TrialResult) -> str:
        """Why a repetition's end ends the protocol: a safety stop or a fault in its own
        words, else what stopped it (the operator, a browser leaving, the shutdown)."""
        if result.status in ("completed", "stopped") and self.halt.is_set():
            return f"Stopped {self.halt.why}."
        return result_stop_words(result) or f"Stopped {BY_OPERATOR}."

    def on_tick(self) -> None:
        """Start the next repetition once the rest is over, if the glove is still ready; end
        a halted protocol, or one whose grasp is gone; try an unsaved end again."""
        self._watch_ends()
        st, spec = self.status, self._spec
        if not st.active or spec is None or self._end_if_halted():
            return
        if st.phase == "grasping":
            if self._core.state.trial.phase == "idle":   # its result never reached us
                self._end("stopped", f"Ended in {_which(st)}: its grasp ended without a "
                                     "result. The station's log has the details.", st.done)
            return
        now = time.monotonic()
        if now < st.resume_at:
            left = math.ceil(st.resume_at - now)
            if left != st.rest_left_s:
                self._core.set(protocol=replace(st, rest_left_s=left))
            return
        problem = self._glove_problem(spec)
        if problem:
            self._end("stopped", f"Ended before {_which(st)}: {problem}", st.done)
            return
        self._start_repetition()

    def _glove_problem(self, spec: ExerciseProtocol) -> str | None:
        """Why the next repetition cannot start (`Trials.glove_problem`); a store that cannot
        be read is one such reason (asking again each tick would start the grasp late)."""
        try:
            return self._trials.glove_problem(spec.grasp_type, spec.object_name, True)
        except STORE_ERRORS:
            log.exception("protocol: the glove's readiness could not be read")
            return UNREADABLE_WORDS

    def _end_if_halted(self) -> bool:
        """End a halted protocol that no trial's result will end (at rest, or with no grasp
        running); True if it ended."""
        st = self.status
        if not self.halt.is_set() or not st.active or (
                st.phase == "grasping" and self._core.state.trial.phase != "idle"):
            return False
        self._end("stopped", f"Stopped {self.halt.why} {_where(st)}.", st.done)
        return True

    def on_stop(self) -> None:
        """Stop reached the loop: a protocol at rest (or with no grasp running) ends now; one
        mid-grasp ends with its trial's result."""
        self.halt.set(BY_OPERATOR)
        self._end_if_halted()

    def on_shutdown(self) -> None:
        """The app is stopping (its runners closed, their last results handled): a protocol
        still under way ends as stopped by the shutdown, rather than left `running` (read
        later as a crash); the recorder's last commit writes it."""
        self.halt.set(BY_SHUTDOWN)
        self._end_if_halted()
        if self.status.active:                   # a grasp whose result never came
            self._end("stopped", f"Stopped {self.halt.why} {_where(self.status)}.",
                      self.status.done)

    def _end(self, status: str, why: str, done: int) -> None:
        """End the protocol: at once in the app (the station takes grasps again), and in the
        store through the recorder, after its last repetition's end (never waiting on a
        database another program holds: `_watch_ends` tells what it does not take)."""
        core, st, spec = self._core, self.status, self._spec
        assert st.run_id is not None and spec is not None
        self._spec, self._trial_id = None, None
        self._ends.append(_PendingEnd(st.run_id, core.recorder.end_protocol_run(
            st.run_id, status, why), time.monotonic()))
        words = (f"Protocol ({spec.grasp_type} grasp of the {object_words(spec.object_name)}): "
                 f"{done} of {spec.total} repetitions done. {why}")
        core.log_event("operator_action", f"protocol {st.run_id} {status}: {why}")
        core.set(protocol=replace(st, phase="ended", done=done, words=words))

    def _watch_ends(self) -> None:
        """An alarm for a protocol's end the database has not taken in END_WAIT_S (the
        recorder keeps trying), and one for an end it lost."""
        now = time.monotonic()
        for end in list(self._ends):
            if end.future.done():
                self._ends.remove(end)
                exc = end.future.exception()
                if exc is not None:
                    log.error("protocol %s: its end could not be stored: %r", end.run_id, exc)
                    self._core.raise_alarm(END_LOST_ALARM,
                                           detail=f"protocol {end.run_id}: {exc!r}")
            elif not end.told and now - end.since >= END_WAIT_S:
                end.told = True
                self._core.raise_alarm(END_UNSAVED_ALARM, detail=f"protocol {end.run_id}")


@dataclass
class _PendingEnd:
    run_id: int
    future: Future[None]
    since: float            # monotonic s when it was queued
    told: bool = False      # the END_UNSAVED alarm was raised
