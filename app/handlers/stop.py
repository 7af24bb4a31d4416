"""Stop and alarms: the Stop button from any browser, and acknowledging an alarm.

Stop takes effect before its request is handled: the view's callback calls
`Runners.stop_now` directly; the request that follows logs it and shows "Stopping".
Alarms are raised by the glove link and the trials (`AppCore.raise_alarm`); a grasp cannot
start until each is acknowledged.
"""

from __future__ import annotations

import logging
from dataclasses import replace

from app import requests as rq
from app.core import AppCore
from app.runners import Runners
from sessions.errors import SessionStoreError

log = logging.getLogger(__name__)


class StopAndAlarms:
    def __init__(self, core: AppCore, runners: Runners) -> None:
        self._core = core
        self._runners = runners

    def on_stop(self, req: rq.Stop) -> None:
        self.stop_all(f"Stop pressed in browser {req.client_id}")

    def stop_all(self, why: str) -> None:
        """Stop both runners, show that the grasp is stopping, and log why."""
        core = self._core
        self._runners.stop_now()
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
                    core.store.acknowledge_event(a.event_id, core.cfg.operator)
                except SessionStoreError:
                    log.exception("could not mark event acknowledged")
            core.log_event("operator_action", f"alarm acknowledged: {a.message}")
        core.set(alarms=alarms, message="")
