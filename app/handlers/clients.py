"""Browsers: one joins (a view is built, or the code prompt when access needs a code), is
unlocked by the access code, takes control, or leaves.

A browser that joins or reconnects is brought up to the current state (`populate`). The
documented rule for leaving: if the browser in control goes away while a grasp runs, the
grasp is stopped and the glove opens; a browser that only watches may leave freely.
"""

from __future__ import annotations

import logging

import viser

from app import requests as rq
from app.core import AppCore
from app.handlers.calibration import CalibrationControl
from app.handlers.glove_link import GloveLink
from app.handlers.patients import Patients
from app.handlers.review import Review
from app.handlers.stop import StopAndAlarms
from app.runners import Runners
from app.view import ClientView
from glove.hand_pose import glove_pose

log = logging.getLogger(__name__)


class Clients:
    def __init__(self, core: AppCore, runners: Runners, stop: StopAndAlarms,
                 patients: Patients, review: Review, glove_link: GloveLink,
                 calibration: CalibrationControl) -> None:
        self._core = core
        self._runners = runners
        self._stop = stop
        self._patients = patients
        self._review = review
        self._glove_link = glove_link
        self._calibration = calibration

    def on_joined(self, req: rq.ClientJoined) -> None:
        core = self._core
        client = req.handle
        if not isinstance(client, viser.ClientHandle):
            raise TypeError(f"ClientJoined.handle must be a viser ClientHandle, got {client!r}")
        view = ClientView(client, core.params, core.submit, core.hub.objects_for,
                          locked=core.gate.required, stop_now=self._runners.stop_now)
        with core.lock:
            core.views[req.client_id] = view
        if not core.gate.required:
            self.populate(view)

    def on_left(self, req: rq.ClientLeft) -> None:
        core = self._core
        with core.lock:
            core.views.pop(req.client_id, None)
        if core.state.controller == req.client_id:
            # Documented rule: a grasp never runs unattended. If the browser in control goes
            # away mid-trial, the trial is stopped and the glove opens.
            if core.state.trial.phase == "running":
                self._stop.stop_all("the controlling browser disconnected")
                core.log_event("operator_action", "browser in control disconnected: "
                                                  "trial stopped")
            core.set(controller=None)

    def on_unlock(self, req: rq.Unlock) -> None:
        core = self._core
        view = core.views.get(req.client_id)
        if view is None or view.unlocked:
            return
        if core.gate.check(req.client_id, req.code):
            view.build()
            self.populate(view)
            log.info("browser %d unlocked", req.client_id)
        else:
            view.refuse_code()
            log.warning("browser %d entered a wrong access code", req.client_id)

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
        if core.state.glove.connected:
            self._glove_link.show_table(view)
        self._calibration.show_current(view)
        core.animator.refresh()
