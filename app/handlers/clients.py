"""Browsers: one joins (a view is built, or the code prompt when access needs a code), is
unlocked by the access code (tries limited per source address, each wrong one stored in the
security log, the code never), takes control, or leaves.

A browser that joins or reconnects is brought up to the current state (`populate`). The
documented rule for leaving: if the browser in control goes away while a grasp runs, the
grasp is stopped and the glove opens; a browser that only watches may leave freely.
"""

from __future__ import annotations

import logging

import viser

from app import requests as rq
from app.access import wait_words
from app.core import AppCore
from app.handlers.calibration import CalibrationControl
from app.handlers.glove_link import GloveLink
from app.handlers.patients import Patients
from app.handlers.review import Review
from app.handlers.stop import StopAndAlarms
from app.view import ClientView
from app.web_guard import UNKNOWN_PEER
from glove.hand_pose import glove_pose

log = logging.getLogger(__name__)
FORGED_STORED_PER_BROWSER = 20


class Clients:
    def __init__(self, core: AppCore, stop: StopAndAlarms,
                 patients: Patients, review: Review, glove_link: GloveLink,
                 calibration: CalibrationControl) -> None:
        self._core = core
        self._stop = stop
        self._patients = patients
        self._review = review
        self._glove_link = glove_link
        self._calibration = calibration
        self._sources: dict[int, str] = {}      # client id -> peer address
        self._lockouts_logged: set[tuple[str, int]] = set()
        self._forged: dict[int, int] = {}       # client id -> forged inputs seen

    def on_joined(self, req: rq.ClientJoined) -> None:
        core = self._core
        client = req.handle
        if not isinstance(client, viser.ClientHandle):
            raise TypeError(f"ClientJoined.handle must be a viser ClientHandle, got {client!r}")
        view = ClientView(client, core.params, core.submit, core.hub.objects_for,
                          locked=core.gate.required)
        # Where it came from, read now: the guard forgets it when the browser leaves.
        self._sources[req.client_id] = core.guard.peer_of(req.client_id)
        with core.lock:
            core.views[req.client_id] = view
        if not core.gate.required:
            self.populate(view)

    def on_left(self, req: rq.ClientLeft) -> None:
        core = self._core
        with core.lock:
            core.views.pop(req.client_id, None)
        self._sources.pop(req.client_id, None)
        self._forged.pop(req.client_id, None)
        if core.state.controller == req.client_id:
            # Documented rule: a grasp never runs unattended. If the browser in control goes
            # away mid-trial, the trial is stopped and the glove opens.
            if core.state.trial.phase == "running" or core.state.protocol.active:
                self._stop.stop_all("the controlling browser disconnected")
                core.log_event("operator_action", "browser in control disconnected: "
                                                  "trial stopped")
            core.set(controller=None)

    def on_unlock(self, req: rq.Unlock) -> None:
        core = self._core
        view = core.views.get(req.client_id)
        if view is None or view.unlocked:
            return
        source = self._sources.get(req.client_id, UNKNOWN_PEER)
        verdict = core.gate.check(source, req.code)
        if verdict.ok:
            view.build()
            self.populate(view)
            log.info("browser %d unlocked", req.client_id)
        elif verdict.locked_out:
            view.refuse_code(wait_words(verdict.wait_s))
            # Once per address and failure count: waiting tries must not flood the log.
            if (source, verdict.failures) not in self._lockouts_logged:
                self._lockouts_logged.add((source, verdict.failures))
                core.log_security("code_locked_out", source,
                                  f"browser {req.client_id}: try refused unread, "
                                  f"{verdict.failures} wrong codes from this address, "
                                  f"wait {wait_words(verdict.wait_s)}")
        else:
            view.refuse_code()
            core.log_security("code_failed", source,
                              f"browser {req.client_id}: wrong access code "
                              f"({verdict.failures} from this address)")

    def on_forged(self, req: rq.ForgedInput) -> None:
        """Store it (at most FORGED_STORED_PER_BROWSER per browser: a flood stays small)."""
        n = self._forged[req.client_id] = self._forged.get(req.client_id, 0) + 1
        if n <= FORGED_STORED_PER_BROWSER:
            source = self._sources.get(req.client_id, UNKNOWN_PEER)
            more = " (no more stored for this browser)" if n == FORGED_STORED_PER_BROWSER \
                else ""
            self._core.log_security("forged_message", source,
                                    f"browser {req.client_id}: ignored {req.what}{more}")

    def on_take_control(self, req: rq.TakeControl) -> None:
        self._core.set(controller=req.client_id, message="")
        self._core.log_event("operator_action", f"browser {req.client_id} took control")

    def populate(self, view: ClientView) -> None:
        """Bring a new (or reconnected) browser up to the current state."""
        core = self._core
        if core.state.controller is None:
            core.set(controller=view.id)
        view.show_state(core.state)
        view.show_ports(core.hub.list_ports())
        self._patients.refresh([view])
        self._review.refresh([view])
        view.show_pose(glove_pose(core.params, {}))
        self._calibration.show_current(view)
        core.animator.refresh()
