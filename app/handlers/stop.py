"""Stop and alarms: the Stop button from any browser, and acknowledging an alarm.

Stop takes effect before its request is handled: the Stop bar's door (app/stop_bar.py) calls
`stop_now` on the server's thread, which sets the runners' stop events and cancels a running
calibration; the request that follows logs it and shows "Stopping".
Alarms are raised by the glove link and the trials (`AppCore.raise_alarm`); a grasp cannot
start until each is acknowledged. What runs in steps (an exercise protocol) holds a `Halt`,
set by every stop with the reason it ends for.
"""

from __future__ import annotations

import logging
import threading
from dataclasses import replace

from app import requests as rq
from app.core import AppCore
from app.handlers.calibration import CalibrationControl
from app.runners import Runners
from sessions.errors import SessionStoreError

log = logging.getLogger(__name__)


PRESSED = {"button": "Stop button", "key": "Esc key"}
BY_OPERATOR = "by the operator"
"""Why the Stop bar stopped a protocol, as "Stopped ..." says it."""


class Halt:
    """A stop for what runs in steps, with the first reason given since `clear` (any
    thread): the step that ends says why ("Stopped because the station was shut down")."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._why = ""

    def set(self, why: str) -> None:
        """Halt, "Stopped {why}." being the reason ("by the operator", "because ...")."""
        with self._lock:
            self._why = self._why or why

    def clear(self) -> None:
        with self._lock:
            self._why = ""

    def is_set(self) -> bool:
        return bool(self._why)

    @property
    def why(self) -> str:
        return self._why


class StopAndAlarms:
    def __init__(self, core: AppCore, runners: Runners,
                 calibration: CalibrationControl) -> None:
        self._core = core
        self._runners = runners
        self._calibration = calibration
        # Set at once by every press (any thread): what runs in steps (an exercise
        # protocol) must not start its next step after a Stop.
        self.halts: list[Halt] = []

    def stop_now(self, address: str, how: str) -> str:
        """The Stop bar's press, on the server's thread: stop everything that moves at once
        (thread-safe, no wait), queue the request that logs it, and say what was stopped."""
        what = self.moving()
        for halt in self.halts:
            halt.set(BY_OPERATOR)
        self._runners.stop_now()
        cal = self._calibration.session
        if cal is not None and not cal.finished:
            cal.cancel()          # thread-safe: opens the glove at the safe speed
        self._core.submit(rq.Stop(client_id=-1, address=address, how=how))
        return {"glove": "Stopped: the glove is opening.",
                "calibration": "Stopped: the calibration ends and the glove opens.",
                "sim": "Stopped: the simulation preview ends (no glove was moving).",
                "": "Nothing was moving. Stop stays ready."}[what]

    def moving(self) -> str:
        """What a stop now would stop: "glove", "calibration", "sim" or "" (any thread)."""
        glove, sim = self._runners.glove, self._runners.sim
        cal = self._calibration.session
        if glove is not None and glove.busy:
            return "glove"
        if cal is not None and not cal.finished:
            return "calibration"
        if sim is not None and sim.busy:
            return "sim"
        return ""

    def on_stop(self, req: rq.Stop) -> None:
        """Log the Stop bar's press and show "Stopping" (`stop_now` has stopped already: a
        second stop here would only move `Runners.stop_clicked_at` past the real press)."""
        pressed = PRESSED.get(req.how, "Stop")
        self._stopping(f"{pressed} pressed in the browser at "
                       f"{req.address or 'an unknown address'}")

    def stop_all(self, why: str) -> None:
        """Stop both runners and a running calibration (as the Stop bar does), show that the
        grasp is stopping, and log why ("the controlling browser disconnected": a protocol
        ends "because" of it)."""
        for halt in self.halts:
            halt.set(f"because {why}")
        self._runners.stop_now()
        cal = self._calibration.session
        if cal is not None and not cal.finished:
            cal.cancel()          # thread-safe: opens the glove at the safe speed
        self._stopping(why)

    def _stopping(self, why: str) -> None:
        core = self._core
        if core.state.trial.phase == "running":
            core.set(trial=replace(core.state.trial, phase="stopping"),
                     message=f"Stopping: {why}")
        core.log_event("operator_action", f"stop: {why}")

    def on_acknowledge(self, req: rq.AcknowledgeAlarm) -> None:
        core = self._core
        alarms = tuple(a for a in core.state.alarms if a.id != req.alarm_id)
        gone = [a for a in core.state.alarms if a.id == req.alarm_id]
        for a in gone:
            if a.event_id is not None:
                try:
                    core.store.acknowledge_event(a.event_id, core.actor(req.client_id))
                except SessionStoreError:
                    log.exception("could not mark event acknowledged")
            core.log_event("operator_action", f"alarm acknowledged: {a.message}")
        core.set(alarms=alarms, message="")
