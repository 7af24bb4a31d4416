"""The ExoGlove browser app's loop: one queue, one thread, one table from message to handler.

Threads: viser's pool runs widget callbacks, which only enqueue Requests (app/requests.py);
the ticker, the grasp runners and the calibration worker enqueue Messages (app/messages.py).
The loop thread drains the queue and calls each item's handler from `ExoGloveApp.dispatch`
(built in `_dispatch_table`, the one place to read which code handles what); it is the only
thread that changes the app's state, talks to the store and builds views. Each GraspRunner
thread owns its device, the Recorder thread its database connection, and the animator thread
pushes interpolated poses to the scenes at 30 Hz.

The handlers live by concern in app/handlers/ (clients, stop and alarms, patients and
sessions, trials, exercise protocols, glove link, calibration, review); they share `AppCore` (app/core.py) and
call each other only through the methods passed to their constructors. `app.wiring.build_app`
builds the store, recorder, devices and server this class is given.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from collections.abc import Callable
from typing import Any

import viser

from app import messages as msg
from app import requests as rq
from app.animator import Animator
from app.config import AppConfig
from app.core import AppCore, Parts
from app.devices import DeviceHub
from app.handlers.calibration import CalibrationControl
from app.handlers.clients import Clients
from app.handlers.glove_link import GloveLink
from app.handlers.patients import Patients, Sessions
from app.handlers.protocols import BY_SHUTDOWN, Protocols
from app.handlers.review import Review
from app.handlers.stop import StopAndAlarms
from app.handlers.trials import Trials
from app.runners import Runners
from app.state import AppState
from app.view import ClientView
from glove.hand_pose import GlovePose
from policy.runner import GraspRunner
from sessions.recorder import Recorder
from sessions.store import SessionStore

log = logging.getLogger(__name__)

SHUTDOWN_DRAIN_S = 5.0
"""How long a stopping app waits for its loop to handle what is queued (the runners' last
results and events) before it stops the loop."""

Handler = Callable[[Any], None]
# Requests a locked browser (one that has not entered the access code) may still send.
WHILE_LOCKED: tuple[type[rq.Request], ...] = (rq.Unlock, rq.ClientJoined, rq.ClientLeft)



class ExoGloveApp:
    """The loop and its table over handlers built on `parts`; `start` runs it (see module)."""

    def __init__(self, parts: Parts) -> None:
        self._queue: queue.Queue[object | None] = queue.Queue()
        self._stop = threading.Event()
        core = self.core = AppCore(parts, self.submit)
        self.runners = Runners(core)
        self.review = Review(core)
        self.sessions = Sessions(core)
        self.calibration = CalibrationControl(core)
        self.patients = Patients(core, self.runners, self.sessions, self.review,
                                 self.calibration)
        self.calibration.on_hand_stored = self.patients.refresh
        self.stop_alarms = StopAndAlarms(core, self.runners, self.calibration)
        self.glove_link = GloveLink(core, self.runners, self.calibration)
        self.trials = Trials(core, self.runners, self.sessions, self.calibration, self.review)
        self.protocols = Protocols(core, self.trials, self.sessions)
        # After the protocol's listener: a repetition's end is compared once it has ended.
        self.trials.ended_listeners.append(self.review.on_trial_ended)
        self.stop_alarms.halts.append(self.protocols.halt)
        self.clients = Clients(core, self.stop_alarms, self.patients,
                               self.review, self.glove_link, self.calibration)
        self.dispatch: dict[type, Handler] = self._dispatch_table()
        # Refusals at the web door go to the security log through the queue (the loop
        # thread alone writes the store); those before this line are only logged.
        parts.guard.sink = lambda r: self.submit(msg.SecurityNotice(r.kind, r.source,
                                                                    r.detail))
        # The Stop bar on every page reaches the runners from the server's thread.
        parts.door.on_stop = self.stop_alarms.stop_now
        # Browsers that open the page before `start` are queued and handled once it runs.
        parts.server.on_client_connect(lambda c: self.submit(rq.ClientJoined(c.client_id, c)))
        parts.server.on_client_disconnect(lambda c: self.submit(rq.ClientLeft(c.client_id)))
        self._thread = threading.Thread(target=self._loop, name="exoglove-app", daemon=True)
        self._ticker = threading.Thread(target=self._tick_loop, name="exoglove-tick",
                                        daemon=True)

    def _dispatch_table(self) -> dict[type, Handler]:
        """Which handler each request and message goes to (tests check it covers them all)."""
        return {
            # browsers and access
            rq.ClientJoined: self.clients.on_joined,
            rq.ClientLeft: self.clients.on_left,
            rq.Unlock: self.clients.on_unlock,
            rq.SignOut: self.clients.on_sign_out,
            rq.TakeControl: self.clients.on_take_control,
            rq.ForgedInput: self.clients.on_forged,
            # stop and alarms
            rq.Stop: self._on_stop,
            rq.AcknowledgeAlarm: self.stop_alarms.on_acknowledge,
            # patients
            rq.SelectPatient: self.patients.on_select,
            rq.CreatePatient: self.patients.on_create,
            rq.UpdatePatientLimits: self.patients.on_update_limits,
            rq.ArchivePatient: self.patients.on_archive,
            rq.ListPatients: self.patients.on_list,
            # grasps
            rq.ChooseGrasp: self.trials.on_choose_grasp,
            rq.Preview: self.trials.on_preview,
            rq.RunOnGlove: self.trials.on_run_on_glove,
            msg.RunnerMessage: self.trials.on_runner,
            rq.StartProtocol: self.protocols.on_start,
            # the glove: link and calibration
            rq.ConnectGlove: self.glove_link.on_connect,
            rq.DisconnectGlove: self.glove_link.on_disconnect,
            msg.Tick: self._on_tick,
            rq.CalibrationAction: self.calibration.on_action,
            msg.CalibrationProgress: self.calibration.on_progress,
            # review and the model tab
            rq.ShowTrial: self.review.on_show_trial,
            rq.ReplayAt: self.review.on_replay_at,
            rq.ShowLive: self.review.on_show_live,
            rq.ShowSessionEvents: self.review.on_session_events,
            rq.ExportPatient: self.review.on_export,
            rq.ProgressReport: self.review.on_progress_report,
            rq.RecordVerdict: self.review.on_verdict,
            rq.PoseFromSliders: self.review.on_pose,
            # the security log
            msg.SecurityNotice: self._on_security_notice,
            msg.ShuttingDown: self._on_shutting_down,
            # the loop itself
            msg.Barrier: _release,
        }

    # --- what callers and tests read ---------------------------------------------------------
    @property
    def port(self) -> int:
        return self.core.server.get_port()

    @property
    def state(self) -> AppState:
        return self.core.state

    @property
    def cfg(self) -> AppConfig:
        return self.core.cfg

    @property
    def store(self) -> SessionStore:
        return self.core.store

    @property
    def recorder(self) -> Recorder:
        return self.core.recorder

    @property
    def hub(self) -> DeviceHub:
        return self.core.hub

    @property
    def server(self) -> viser.ViserServer:
        return self.core.server

    @property
    def views(self) -> dict[int, ClientView]:
        return self.core.views

    @property
    def animator(self) -> Animator:
        return self.core.animator

    @property
    def sim_runner(self) -> GraspRunner | None:
        return self.runners.sim

    @property
    def glove_runner(self) -> GraspRunner | None:
        return self.runners.glove

    @property
    def stop_clicked_at(self) -> float | None:
        return self.runners.stop_clicked_at

    @property
    def last_model_pose(self) -> GlovePose | None:
        return self.review.last_model_pose

    # --- lifecycle -------------------------------------------------------------------------
    def submit(self, item: object) -> None:
        """Queue a Request or Message for the loop (any thread)."""
        self._queue.put(item)

    def start(self) -> ExoGloveApp:
        """Start the runners' and the app's threads, and take browsers from now on."""
        self.runners.start()
        if self.core.cfg.glove:
            self.submit(rq.ConnectGlove(client_id=-1, port=self.core.cfg.glove))
        self._thread.start()
        self._ticker.start()
        self.core.animator.start()
        return self

    def stop(self) -> None:
        """Open and close the gloves, let the loop store what their runners said last (a
        trial stopped by the shutdown ends as stopped, not as interrupted, and so does an
        exercise protocol under way), then stop the loop and close the session, store and
        server."""
        self.protocols.halt.set(BY_SHUTDOWN)    # first: a rest ending now starts nothing
        self.runners.close()
        if self._thread.is_alive():
            self.submit(msg.ShuttingDown())
            self.wait_idle(SHUTDOWN_DRAIN_S)
        self._stop.set()
        self._queue.put(None)
        if self._thread.ident is not None:   # an app built but never started stops too
            self._thread.join(timeout=5.0)
        core = self.core
        core.animator.close()
        core.hub.close()
        self.sessions.end()
        core.recorder.close()
        core.store.close()
        core.server.stop()

    def wait_idle(self, timeout_s: float = 10.0) -> bool:
        """Block until every queued item has been handled (tests)."""
        done = threading.Event()
        self.submit(msg.Barrier(done))
        return done.wait(timeout_s)

    def _on_stop(self, req: rq.Stop) -> None:
        self.stop_alarms.on_stop(req)
        self.protocols.on_stop()

    def _on_shutting_down(self, _: msg.ShuttingDown) -> None:
        self.protocols.on_shutdown()

    def _on_tick(self, tick: msg.Tick) -> None:
        self.glove_link.on_tick(tick)
        self.clients.sign_out_idle()
        self.protocols.on_tick()

    def _on_security_notice(self, notice: msg.SecurityNotice) -> None:
        self.core.log_security(notice.kind, notice.source, notice.detail)

    def _tick_loop(self) -> None:
        while not self._stop.wait(msg.TICK_S):
            self.submit(msg.Tick())

    # --- the loop ------------------------------------------------------------------------------
    def _loop(self) -> None:
        while not self._stop.is_set():
            item = self._queue.get()
            if item is None:
                continue
            try:
                self._handle(item)
            except Exception:  # one failed request must not stop the app
                log.exception("request %r failed", item)
                self.core.set(message="That could not be done: the station hit an error it "
                                      "did not expect. The station's log has the details.")

    def _handle(self, item: object) -> None:
        handler = self.dispatch.get(type(item))
        if handler is None:
            raise TypeError(f"no handler for {item!r}")
        if isinstance(item, rq.Request) and item.client_id >= 0 \
                and not isinstance(item, WHILE_LOCKED):
            view = self.core.views.get(item.client_id)
            if view is None or not view.unlocked:
                return   # a locked browser can change nothing
            view.last_active_s = time.monotonic()
            if isinstance(item, rq.CalibrationAction) and not self.calibration.permitted(
                    item, view):
                return
        handler(item)


def _release(barrier: msg.Barrier) -> None:
    barrier.done.set()
