"""Browsers: one joins (the sign-in prompt, with the access code where the station needs
one; the view at once in --demo), signs in (tries limited per source address, each failure
stored in the security log, a code or password never), takes control, signs out (or is
signed out when unused, app/sign_in.py), or leaves.

A browser that joins or reconnects is brought up to the current state (`populate`). The
documented rule for leaving: if the browser in control goes away while a grasp runs, the
grasp is stopped and the glove opens; a browser that only watches may leave freely.
"""

from __future__ import annotations

import logging
import time

import viser

from app import requests as rq
from app.access import Verdict, wait_words
from app.core import AppCore
from app.handlers.calibration import CalibrationControl
from app.handlers.glove_link import GloveLink
from app.handlers.patients import Patients
from app.handlers.review import Review
from app.handlers.stop import StopAndAlarms
from app.sign_in import idle_words
from app.view import ClientView
from app.web_guard import UNKNOWN_PEER
from glove.hand_pose import glove_pose
from sessions.records import Operator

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
        self._lockouts_logged: set[tuple[str, int]] = set()          # access code
        self._sign_in_lockouts_logged: set[tuple[str, int]] = set()
        self._forged: dict[int, int] = {}       # client id -> forged inputs seen

    def on_joined(self, req: rq.ClientJoined) -> None:
        core = self._core
        client = req.handle
        if not isinstance(client, viser.ClientHandle):
            raise TypeError(f"ClientJoined.handle must be a viser ClientHandle, got {client!r}")
        view = ClientView(client, core.params, core.submit, core.hub.objects_for,
                          ask_code=core.gate.required, ask_sign_in=core.sign_in_required)
        # Where it came from, read now: the guard forgets it when the browser leaves.
        self._sources[req.client_id] = core.guard.peer_of(req.client_id)
        with core.lock:
            core.views[req.client_id] = view
        if view.unlocked:
            self.populate(view)

    def on_left(self, req: rq.ClientLeft) -> None:
        core = self._core
        with core.lock:
            core.views.pop(req.client_id, None)
        self._sources.pop(req.client_id, None)
        self._forged.pop(req.client_id, None)
        if core.state.controller == req.client_id:
            # Documented rule: the glove never moves unattended. If the browser in control
            # goes away mid-trial or mid-calibration (a hand identification presses the
            # patient's fingers), it is stopped and the glove opens.
            if (core.state.trial.phase == "running" or core.state.protocol.active
                    or self._stop.moving()):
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
        if verdict.ok and core.sign_in_required:
            self._sign_in(view, source, req)
        elif verdict.ok:
            view.build(None)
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
            view.refuse_code(next_wait=wait_words(verdict.next_wait_s)
                             if verdict.next_wait_s > 0 else None)
            core.log_security("code_failed", source,
                              f"browser {req.client_id}: wrong access code "
                              f"({verdict.failures} from this address)")

    def _sign_in(self, view: ClientView, source: str, req: rq.Unlock) -> None:
        core = self._core
        found: list[Operator] = []

        def right() -> bool:
            op = core.store.verify_operator(req.name, req.secret)
            found.extend([op] if op is not None else [])
            return op is not None

        verdict: Verdict = core.sign_in_gate.limited(source, right)
        if verdict.ok:
            op = found[0]
            view.build(op)
            view.last_active_s = time.monotonic()
            self.populate(view)
            core.log_security("signed_in", source,
                              f"browser {req.client_id}: {op.name} ({op.role}) signed in")
            return
        if not verdict.locked_out and not core.store.operators():
            view.refuse_sign_in(no_accounts=True)
        else:
            view.refuse_sign_in(wait_words(verdict.wait_s) if verdict.locked_out else None,
                                next_wait=wait_words(verdict.next_wait_s)
                                if verdict.next_wait_s > 0 else None)
        # The name only if it is an account's: a password typed into the name field
        # must not reach the log.
        known = any(o.name.casefold() == req.name.strip().casefold()
                    for o in core.store.operators(include_disabled=True))
        who = f"as {req.name.strip()!r}" if known else "with a name that has no account"
        if verdict.locked_out:
            if (source, verdict.failures) not in self._sign_in_lockouts_logged:
                self._sign_in_lockouts_logged.add((source, verdict.failures))
                core.log_security("sign_in_locked_out", source,
                                  f"browser {req.client_id}: sign-in {who} refused unread, "
                                  f"{verdict.failures} failures from this address, wait "
                                  f"{wait_words(verdict.wait_s)}")
        else:
            core.log_security("sign_in_failed", source,
                              f"browser {req.client_id}: sign-in {who} failed "
                              f"({verdict.failures} from this address)")

    def on_sign_out(self, req: rq.SignOut) -> None:
        self.sign_out(req.client_id, "You signed out.", "signed out")

    def sign_out(self, client_id: int, shown: str, logged: str) -> None:
        """Take browser `client_id` back to the sign-in prompt, which says `shown`; it gives
        up control (a grasp it runs is stopped first, as when it leaves). `logged`: what the
        security log says the operator did."""
        core = self._core
        view = core.views.get(client_id)
        if view is None or not view.unlocked or view.operator is None:
            return
        name = view.operator.name
        if core.state.controller == client_id:
            if core.state.grasping or self._stop.moving():
                self._stop.stop_all(f"{name} signed out")
                core.log_event("operator_action", f"{name} signed out: trial stopped")
            core.set(controller=None)
        view.sign_out(shown)
        core.log_security("signed_out", self._sources.get(client_id, UNKNOWN_PEER),
                          f"browser {client_id}: {name} {logged}")
        core.animator.refresh()

    def sign_out_idle(self) -> None:
        """Sign out every browser unused for the configured time, but never one whose grasp,
        protocol or calibration is moving the glove: it is being watched."""
        core = self._core
        limit_s = core.cfg.idle_sign_out_s
        now = time.monotonic()
        for cid, view in list(core.views.items()):
            if not view.unlocked or view.operator is None \
                    or now - view.last_active_s < limit_s:
                continue
            if core.state.controller == cid and (core.state.grasping
                                                  or self._calibration.running):
                continue
            idle = f"after {idle_words(limit_s)} without use"
            self.sign_out(cid, f"Signed out {idle}.", f"signed out {idle}")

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
