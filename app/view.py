"""One browser's view: the sign-in prompt, or the top bar, the tabs and the 3D scene.

Every widget callback only builds a Request and submits it; the app's loop thread calls the
`show_*` methods. Each browser has its own view (viser per-client GUI and scene), so a
locked browser (not signed in, or without the station's access code) receives nothing but
the prompt and the Stop bar, and a reconnecting one is built from the current state.
Signing out (or being signed out when idle) takes the whole UI and scene away again.
"""

# `# type: ignore[misc]` on `handle.value = ...`: viser's input handles declare a setter that
# mypy does not see through their generic base (it reports the property read-only).

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from typing import Literal

import viser

from app import requests as rq
from app.glove_scene import GloveScene
from app.panels.base import Submit
from app.panels.calibration import GlovePanel
from app.panels.grasp import GraspPanel
from app.panels.patient import PatientPanel
from app.panels.review import ReviewPanel
from app.sign_in import SECRET_LABEL
from app.state import AppState, calibration_panel_words, calibration_words
from app.words import (
    object_words,
    peak_force_words,
    result_stop_words,
    source_words,
    status_words,
)
from glove.params import GloveParams
from sessions.records import Operator


class ClientView(PatientPanel, GraspPanel, GlovePanel, ReviewPanel):
    """One browser: the sign-in prompt, or the top bar, the tabs (one panel module each) and
    the 3D scene. `operator`: who signed in here (None in --demo, which has no accounts)."""

    def __init__(self, client: viser.ClientHandle, params: GloveParams, submit: Submit,
                 objects_for: Callable[[str], Sequence[tuple[str, str]]], *,
                 ask_code: bool, ask_sign_in: bool) -> None:
        self.client = client
        self.params = params
        self._submit = submit
        self._objects_for = objects_for
        self._object_names: dict[str, str] = {}
        self.unlocked = False
        self.operator: Operator | None = None
        self.last_active_s = time.monotonic()   # the loop thread's clock of its last request
        self.scene: GloveScene | None = None
        self._prompt: list = []
        self._ask_code = ask_code
        self._ask_sign_in = ask_sign_in
        if ask_code or ask_sign_in:
            self._build_prompt()
        else:
            self.build(None)

    # --- sign-in prompt ------------------------------------------------------------------
    def _build_prompt(self, why: str = "") -> None:
        gui = self.client.gui
        asks = " and ".join(w for w, on in (("its access code", self._ask_code),
                                             ("your name and password", self._ask_sign_in))
                            if on)
        md = gui.add_markdown(f"### ExoGlove\nThis glove station needs {asks}. Stop, at the "
                              "bottom left, works without signing in.")
        code = gui.add_text("Access code", initial_value="", visible=self._ask_code)
        name = gui.add_text("Name", initial_value="", visible=self._ask_sign_in)
        secret = gui.add_text(SECRET_LABEL, initial_value="", visible=self._ask_sign_in)
        btn = gui.add_button("Sign in" if self._ask_sign_in else "Unlock",
                             icon=viser.Icon.LOGIN)
        self._prompt_msg = gui.add_markdown(why)

        def unlock(_e: object) -> None:
            answer = {"code": code.value, "name": name.value, "secret": secret.value}
            code.value = secret.value = ""  # type: ignore[misc]
            self._send(rq.Unlock, **answer)

        self._on_click(btn, unlock)
        self._prompt = [md, code, name, secret, btn, self._prompt_msg]

    def refuse_code(self, wait: str | None = None, next_wait: str | None = None) -> None:
        """Say the code was refused; `wait`: how long before the next try is taken (this
        one was not read); `next_wait`: the pause this wrong code started."""
        self._prompt_msg.content = (
            f"Too many wrong codes from this address: try again in {wait}." if wait else
            "That code is not right." + (f" Too many wrong codes from this address: the "
                                         f"next try is read in {next_wait}."
                                         if next_wait else ""))

    def refuse_sign_in(self, wait: str | None = None, no_accounts: bool = False,
                       next_wait: str | None = None) -> None:
        """Say the sign-in was refused (never which of name and password was wrong);
        `wait` and `next_wait` as for refuse_code."""
        self._prompt_msg.content = (
            "This station has no accounts yet: an engineer adds one with "
            "`exoglove operator add`." if no_accounts else
            f"Too many failed sign-ins from this address: try again in {wait}." if wait else
            "That name and password do not match an account." + (
                f" Too many failed sign-ins from this address: the next try is read in "
                f"{next_wait}." if next_wait else ""))

    def sign_out(self, why: str) -> None:
        """Take the UI and the scene away and show the sign-in prompt again, saying `why`."""
        self.unlocked = False
        self.operator = None
        self.client.gui.reset()
        self.client.scene.reset()
        self.scene = None
        self._build_prompt(why)

    def build(self, operator: Operator | None) -> None:
        """The full UI for `operator` (after sign-in, or at once in --demo)."""
        for h in self._prompt:
            h.remove()
        self._prompt = []
        self.operator = operator
        self.unlocked = True
        gui = self.client.gui
        self.scene = GloveScene(self.client.scene, self.params, self.client.atomic)
        self.client.camera.position = (0.32, -0.30, 0.40)
        self.client.camera.look_at = (0.02, 0.0, 0.13)
        self._build_top_bar(gui)
        tabs = gui.add_tab_group()
        with tabs.add_tab("Patient", icon=viser.Icon.USER):
            self._build_patient(gui)
        with tabs.add_tab("Grasp", icon=viser.Icon.HAND_GRAB):
            self._build_grasp(gui)
        with tabs.add_tab("Glove", icon=viser.Icon.PLUG):
            self._build_glove(gui)
        with tabs.add_tab("Review", icon=viser.Icon.HISTORY):
            self._build_review(gui)
        with tabs.add_tab("Model", icon=viser.Icon.CUBE):
            self._build_model(gui)

    # --- top bar ---------------------------------------------------------------------------
    def _build_top_bar(self, gui: viser.GuiApi) -> None:
        # Stop is not here: it is the Stop bar fixed on the page (app/stop_bar.py), which no
        # scrolling, collapsing or modal of this panel can hide.
        who = ("Demo: simulation only, nothing is kept" if self.operator is None
               else f"Signed in: **{self.operator.name}** ({self.operator.role})")
        self.who_md = gui.add_markdown(who)
        self.sign_out_btn = gui.add_button("Sign out", color="gray", icon=viser.Icon.LOGOUT,
                                           visible=self.operator is not None)
        self._on_click(self.sign_out_btn, lambda _e: self._send(rq.SignOut))
        self.status_md = gui.add_markdown("")
        self.control_btn = gui.add_button("Take control", icon=viser.Icon.STEERING_WHEEL)
        self._on_click(self.control_btn, lambda _e: self._send(rq.TakeControl))
        self.alarm_md = gui.add_markdown("", visible=False)
        self.ack_btn = gui.add_button("Acknowledge alarm", color="orange", visible=False)
        self._alarm_id = 0
        self._on_click(self.ack_btn, lambda _e: self._send(rq.AcknowledgeAlarm,
                                                     alarm_id=self._alarm_id))
        self.message_md = gui.add_markdown("")

    def show_state(self, s: AppState) -> None:
        if not self.unlocked:
            return
        you = s.controller == self.id
        control = "you" if you else ("nobody" if s.controller is None else
                                     f"{s.controller_name} at another browser"
                                     if s.controller_name else "another browser")
        g = s.glove
        glove = (f"{'Emulator' if g.kind == 'emulator' else 'Glove'} on {g.port} — "
                 f"{'connected' if g.connected else 'NOT connected'}") if g.kind != "none" \
            else "no glove connected (simulation only)"
        cal = s.calibration
        cal_txt = calibration_words(cal, g)
        trial = "resting between repetitions" if s.protocol.phase == "resting" else "idle"
        if s.trial.phase != "idle":
            trial = (f"{s.trial.phase}: {s.trial.grasp} grasp of the "
                     f"{object_words(s.trial.object_name)} on "
                     f"{source_words(s.trial.source, g.kind)}"
                     + (f", with {s.trial.hand}" if s.trial.hand else ""))
        if s.protocol.active:
            p = s.protocol
            nxt = "next: " if p.phase == "resting" else ""
            trial += (f" (exercise protocol, {nxt}repetition {p.repetition} of {p.repetitions}"
                      + (f", set {p.set_number} of {p.sets}" if p.sets > 1 else "") + ")")
        self.status_md.content = "\n".join([
            f"**Patient:** {s.patient or '— choose one in the Patient tab'}  ",
            f"**Glove:** {glove}  ",
            f"**Calibration:** {cal_txt}  ",
            f"**Now:** {trial}  ",
            f"**Control:** {control}"])
        self.active_cal_md.content = calibration_panel_words(cal, g,
                                                             demo=self.operator is None)
        self.control_btn.visible = not you
        if s.alarms:
            a = s.alarms[0]
            self._alarm_id = a.id
            self.alarm_md.content = f"**⚠ ALARM:** {a.message}"
            self.alarm_md.visible = self.ack_btn.visible = True
        else:
            self.alarm_md.visible = self.ack_btn.visible = False
        self.message_md.content = s.message
        can_act = you and not s.alarms and s.trial.phase == "idle"
        for b in (self.preview_btn,):
            b.disabled = not (can_act and s.patient is not None)
        self.run_btn.disabled = not (can_act and s.patient is not None and g.connected
                                     and cal.valid) or s.protocol.active
        self.protocol_btn.disabled = self.run_btn.disabled
        self.preview_btn.disabled = self.preview_btn.disabled or s.protocol.active
        self.show_protocol(s.protocol)
        self.connect_btn.disabled = not (you and s.trial.phase == "idle") \
            or self.operator is None   # --demo: no glove
        self.disconnect_btn.disabled = not (you and g.kind != "none" and s.trial.phase == "idle")
        if self.scene is not None and s.trial.source is not None:
            self.scene.set_source(f"Showing: {source_words(s.trial.source, g.kind)}")
        self.show_verdict_form(s.result.trial if s.result is not None
                               and s.result_source == "glove" and s.trial.phase == "idle"
                               and not s.result.void else None)   # void: nothing to judge
        if s.result is not None:
            r = s.result
            ok = "**Void**" if r.void else {
                True: "**Success**", False: "**Not successful**",
                None: "**Ended** (on the glove, you judge the grasp: your verdict below)"}[r.success]
            slip = "—" if r.slip_m is None else f"{r.slip_m * 1000:.1f} mm"
            where = source_words(s.result_source, g.kind)
            peak = peak_force_words(r.peak_force, r.peak_over_limit, self.params)
            status = "stopped" if r.void else status_words(r.status)
            self.result_md.content = (f"{ok} ({where}) — {status}; {peak}; "
                                      f"slip {slip}; time {r.duration_s:.1f} s"
                                      + (f". {why}" if (why := result_stop_words(r)) else ""))
            if s.result_source == "sim" and s.result_hand:
                self.result_md.content = (self.result_md.content.rstrip(".")
                                          + f". Preview on {s.result_hand}.")
        else:
            self.result_md.content = ""   # a new patient: the last one's result is not theirs

    def notify(self, title: str, body: str,
               color: Literal["blue", "red", "orange", "green"] = "blue") -> None:
        self.client.add_notification(title, body, auto_close_seconds=6.0, color=color)
