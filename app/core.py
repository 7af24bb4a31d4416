"""What every handler shares: the wired parts, the state snapshot, the browsers' views.

`Parts` is what the factory (app/wiring.py) builds once: settings, glove parameters, access
gate, store, recorder, devices, the viser server, its web guard and its Stop door. `AppCore`
adds the immutable `AppState` that views render, the views themselves, the alarm list's ids
and the event log. Only the app's loop thread calls its methods, except `views_snapshot` (the
animator's thread reads it).
"""

from __future__ import annotations

import logging
import math
import sqlite3
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import TypeVar

import viser

from app import requests as rq
from app.access import AccessGate
from app.animator import Animator
from app.config import AppConfig
from app.devices import DeviceHub
from app.state import Alarm, AppState, Source
from app.stop_bar import StopDoor
from app.view import ClientView
from app.web_guard import WebGuard
from glove.params import GloveParams
from sessions.recorder import Recorder
from sessions.store import SessionStore

log = logging.getLogger(__name__)

T = TypeVar("T")
STORE_BACKOFF_S = 30.0
"""After the database refused a write, the app's events go straight to the recorder for this
long: each direct try would hold the loop for the database's busy timeout (10 s)."""

Submit = Callable[[object], None]


@dataclass(frozen=True)
class Parts:
    """The app's collaborators, built once by `app.wiring.build_parts`."""

    cfg: AppConfig
    params: GloveParams
    gate: AccessGate
    store: SessionStore
    recorder: Recorder
    hub: DeviceHub
    server: viser.ViserServer
    guard: WebGuard
    door: StopDoor          # the Stop bar's door (app/stop_bar.py)


class AppCore:
    """The shared state and the few services every concern uses (set, notify, log, alarm)."""

    def __init__(self, parts: Parts, submit: Submit) -> None:
        self.cfg = parts.cfg
        self.params = parts.params
        self.gate = parts.gate
        self.store = parts.store
        self.recorder = parts.recorder
        self.hub = parts.hub
        self.server = parts.server
        self.guard = parts.guard
        self.door = parts.door
        self.submit = submit
        self.lock = threading.Lock()          # guards `state` and `views`
        controller = parts.hub.controller
        self.state = AppState(policy=f"{controller.name} {controller.version}")
        self.views: dict[int, ClientView] = {}
        # Sign-in tries are limited like the access code's, with counters of their own.
        self.sign_in_gate = AccessGate(code=None)
        self.sign_in_required = not parts.cfg.demo
        self.animator = Animator(parts.params, self.views_snapshot)
        # The trial that events are logged against; written by Trials as one starts and ends.
        self.event_trial_id: int | None = None
        self._alarm_seq = 0
        self._refused_at = -math.inf    # when the database last refused a direct write

    def set(self, **changes: object) -> None:
        """Replace the state snapshot and show it in every unlocked browser."""
        if "controller" in changes:
            cid = changes["controller"]
            view = self.views.get(cid) if isinstance(cid, int) else None
            changes["controller_name"] = (view.operator.name if view is not None
                                          and view.operator is not None else None)
        with self.lock:
            self.state = self.state.with_(**changes)
            views = [v for v in self.views.values() if v.unlocked]
        for v in views:
            v.show_state(self.state)

    def views_snapshot(self) -> list[ClientView]:
        """The unlocked browsers' views (any thread)."""
        with self.lock:
            return [v for v in self.views.values() if v.unlocked]

    def actor(self, client_id: int | None = None) -> str:
        """Who is named on what a request does: the operator signed in at browser
        `client_id`, else (internal requests, None) the one at the browser in control, else
        the configured name (nobody signed in is in control, or --demo)."""
        for cid in (client_id, self.state.controller):
            view = self.views.get(cid) if cid is not None and cid >= 0 else None
            if view is not None and view.operator is not None:
                return view.operator.name
        return self.cfg.operator

    def needs_control(self, req: rq.Request) -> bool:
        """True if `req` may change things: internal (client_id < 0) or from the controller."""
        if req.client_id < 0 or self.state.controller == req.client_id:
            return True
        # Told to the browser that asked only: the shared status line would tell the browser
        # in control, too, to take control.
        view = self.views.get(req.client_id)
        if view is not None:
            view.notify("Not in control", "Another browser has control. Press 'Take control' "
                                          "first.", color="orange")
        return False

    def log_event(self, kind: str, detail: str, *, by: int | None = None,
                  of_trial: tuple[int, int] | None = None,
                  about: Source | None = None) -> int | None:
        """Store an event in the current session (against the live trial), or as the
        station's own where no session is open (a patient's sessions open with their first
        grasp); its id (None: queued to the recorder, the database refusing writes now).
        `by`: the browser whose operator did it (else the one in control); `of_trial`:
        (session id, trial id) of the trial it concerns, where that is not the live one
        (a verdict on an earlier trial); `about`: the device it concerns (the glove's link
        or calibration), filed in the open session only if that session is on this device."""
        who = self.actor(by)
        sid: int | None
        trial: int | None
        if of_trial is not None:
            sid, trial = of_trial
        else:
            sid = self.state.session_id if self._session_is_on(about) else None
            trial = self.event_trial_id if sid is not None else None
        ev = self._stored(
            lambda: self.store.log_event(sid, kind, detail, trial_id=trial, operator=who),
            lambda: self.recorder.log_event(sid, kind, detail, trial_id=trial, operator=who),
            f"event {kind}")
        return None if ev is None else ev.id

    def _stored(self, write: Callable[[], T], queue: Callable[[], None], what: str
                ) -> T | None:
        """`write` to the store now, or `queue` it to the recorder, which commits it when it
        can, where the database refuses writes (another program holds its lock, the disk is
        full) now or did within STORE_BACKOFF_S; None when queued."""
        if time.monotonic() - self._refused_at < STORE_BACKOFF_S:
            queue()
            return None
        try:
            return write()
        except sqlite3.OperationalError as exc:
            self._refused_at = time.monotonic()
            log.warning("%s not stored at once (%s): queued to the recorder", what, exc)
            queue()
            return None

    def _session_is_on(self, about: Source | None) -> bool:
        """Whether an event about `about` (None: the station or the patient) belongs in the
        open session: a glove's event does not go into a simulation preview's session, nor
        into another glove's."""
        on = self.state.session_on
        if about is None or on is None:
            return True
        return on[0] == about and (about == "sim" or on[1] == self.state.glove.identity)

    def log_security(self, kind: str, source: str, detail: str) -> None:
        """Store a refusal in the security log (never with a code in `detail`)."""
        log.warning("security: %s from %s: %s", kind, source, detail)
        self._stored(lambda: self.store.log_security_event(kind, source, detail),
                     lambda: self.recorder.log_security_event(kind, source, detail),
                     f"security event {kind}")

    def raise_alarm(self, message: str, kind: str = "fault", detail: str = "",
                    about: Source | None = None) -> None:
        """Log an event and show an alarm the operator must acknowledge. `message` is what
        the operator reads; `detail`, the technical line, is stored after it; `about` as
        for `log_event`."""
        self._alarm_seq += 1
        event_id = self.log_event(kind, f"{message} [{detail}]" if detail else message,
                                  about=about)
        self.set(alarms=(*self.state.alarms, Alarm(self._alarm_seq, message,
                                                   event_id=event_id)))
        for v in self.views_snapshot():
            v.notify("Alarm", message, color="red")
