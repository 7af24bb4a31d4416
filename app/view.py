"""One browser's view: the code prompt, or the top bar, the tabs and the 3D scene.

Every widget callback only builds a Request and submits it; the app's loop thread calls the
`show_*` methods. Each browser has its own view (viser per-client GUI and scene), so a
locked browser receives nothing but the prompt, and a reconnecting one is built from the
current state.
"""

# `# type: ignore[misc]` on `handle.value = ...`: viser's input handles declare a setter that
# mypy does not see through their generic base (it reports the property read-only).

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np
import viser
from viser import uplot

from app import requests as rq
from app.glove_scene import GloveScene
from app.state import AppState, age_words
from glove.device import ACTUATORS, ROTARY
from glove.grasps import GRASP_TYPES, GRASPS
from glove.hand_pose import GlovePose
from glove.limits import limits_of
from glove.params import DIGITS, GloveParams

Submit = Callable[[rq.Request], None]
PLOT_COLORS = ("#e6550d", "#3182bd", "#31a354", "#756bb1", "#636363", "#d6616b")
SOURCE_WORDS = {"sim": "SIMULATION preview", "glove": "GLOVE"}


def _label(name: str) -> str:
    return "Thumb CMC" if name == "thumb_cmc" else name.capitalize()


class ClientView:
    def __init__(self, client: viser.ClientHandle, params: GloveParams, submit: Submit,
                 objects_for: Callable[[str], Sequence[tuple[str, str]]], locked: bool,
                 stop_now: Callable[[], None]) -> None:
        self.client = client
        self._stop_now = stop_now
        self.params = params
        self._submit = submit
        self._objects_for = objects_for
        self._object_names: dict[str, str] = {}
        self.unlocked = False
        self.scene: GloveScene | None = None
        self._prompt: list = []
        if locked:
            self._build_prompt()
        else:
            self.build()

    @property
    def id(self) -> int:
        return self.client.client_id

    def _send(self, req_type: type, **kw: object) -> None:
        self._submit(req_type(client_id=self.id, **kw))

    # --- access prompt -----------------------------------------------------------------
    def _build_prompt(self) -> None:
        gui = self.client.gui
        md = gui.add_markdown("### ExoGlove\nThis glove station needs its access code.")
        code = gui.add_text("Access code", initial_value="")
        btn = gui.add_button("Unlock")
        self._prompt_msg = gui.add_markdown("")

        def unlock(_e: object) -> None:
            value = code.value
            code.value = ""  # type: ignore[misc]
            self._send(rq.Unlock, code=value)

        btn.on_click(unlock)
        self._prompt = [md, code, btn, self._prompt_msg]

    def refuse_code(self) -> None:
        self._prompt_msg.content = "That code is not right (5 tries a minute)."

    def build(self) -> None:
        """The full UI (after the code, or at once on a loopback server)."""
        for h in self._prompt:
            h.remove()
        self._prompt = []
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
        self.status_md = gui.add_markdown("")
        self.stop_btn = gui.add_button("Stop", color="red", icon=viser.Icon.HAND_STOP,
                                       hint="Stops any grasp at once and opens the glove")
        self.stop_btn.on_click(lambda _e: self._stop())
        self.control_btn = gui.add_button("Take control", icon=viser.Icon.STEERING_WHEEL)
        self.control_btn.on_click(lambda _e: self._send(rq.TakeControl))
        self.alarm_md = gui.add_markdown("", visible=False)
        self.ack_btn = gui.add_button("Acknowledge alarm", color="orange", visible=False)
        self._alarm_id = 0
        self.ack_btn.on_click(lambda _e: self._send(rq.AcknowledgeAlarm,
                                                     alarm_id=self._alarm_id))
        self.message_md = gui.add_markdown("")

    def _stop(self) -> None:
        # Stop sets the runners' stop events at once (thread-safe, no device access), then
        # queues the request that logs it and updates the state.
        self._stop_now()
        self._send(rq.Stop)

    def show_state(self, s: AppState) -> None:
        if not self.unlocked:
            return
        you = s.controller == self.id
        control = "you" if you else ("nobody" if s.controller is None else "another browser")
        g = s.glove
        glove = (f"{'Emulator' if g.kind == 'emulator' else 'Glove'} on {g.port} — "
                 f"{'connected' if g.connected else 'NOT connected'}") if g.kind != "none" \
            else "no glove connected (simulation only)"
        cal = s.calibration
        cal_txt = f"{cal.label}, {age_words(cal.created_at)}" if cal.valid else "none"
        trial = "idle"
        if s.trial.phase != "idle":
            trial = (f"{s.trial.phase}: {s.trial.grasp} grasp of {s.trial.object_name} on "
                     f"{SOURCE_WORDS.get(s.trial.source or '', '')}")
        self.status_md.content = "\n".join([
            f"**Patient:** {s.patient or '— choose one in the Patient tab'}  ",
            f"**Glove:** {glove}  ",
            f"**Calibration:** {cal_txt}  ",
            f"**Now:** {trial}  ",
            f"**Control:** {control}"])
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
                                     and cal.valid)
        self.connect_btn.disabled = not (you and s.trial.phase == "idle")
        self.disconnect_btn.disabled = not (you and g.kind != "none" and s.trial.phase == "idle")
        if self.scene is not None and s.trial.source is not None:
            self.scene.set_source(f"Showing: {SOURCE_WORDS[s.trial.source]}")
        if s.result is not None:
            r = s.result
            ok = {True: "**Success**", False: "**Not successful**",
                  None: "**Ended** (success is judged by you on the glove)"}[r.success]
            slip = "—" if r.slip_m is None else f"{r.slip_m * 1000:.1f} mm"
            where = SOURCE_WORDS.get(s.result_source or "", "")
            self.result_md.content = (f"{ok} ({where}) — {r.status}; peak force "
                                      f"{r.peak_force:.2f} N; slip {slip}; time "
                                      f"{r.duration_s:.1f} s"
                                      + (f"; {r.stop_reason}" if r.stop_reason else ""))

    # --- patient -----------------------------------------------------------------------
    def _build_patient(self, gui: viser.GuiApi) -> None:
        self.patient_dd = gui.add_dropdown("Patient", options=("—",), initial_value="—")
        use = gui.add_button("Use this patient")
        use.on_click(lambda _e: self._send(rq.SelectPatient, code=self.patient_dd.value))
        self.patient_md = gui.add_markdown("")
        with gui.add_folder("New patient", expand_by_default=False):
            self.new_code = gui.add_text("Patient code", initial_value="",
                                         hint="A pseudonymous code, e.g. P-0042 (no names)")
            self.new_hand = gui.add_dropdown("Hand", options=("right", "left"))
            self.new_notes = gui.add_text("Notes", initial_value="", multiline=True)
            self.new_limits = []
            for i, a in enumerate(ACTUATORS):
                dev = self._device_max(i)
                self.new_limits.append(gui.add_number(
                    f"{_label(a)} limit ({'N·m' if i == ROTARY else 'N'})", dev, min=0.0,
                    max=dev, step=0.01 if i == ROTARY else 0.5))
            create = gui.add_button("Create patient")
            create.on_click(lambda _e: self._send(
                rq.CreatePatient, code=self.new_code.value.strip(),
                hand_side=self.new_hand.value, notes=self.new_notes.value,
                force_limits=tuple(float(n.value) for n in self.new_limits)))

    def _device_max(self, i: int) -> float:
        return limits_of(self.params).force_max[i]

    def show_patients(self, codes: Sequence[str], current: str | None, summary: str) -> None:
        if not self.unlocked:
            return
        opts = tuple(codes) or ("—",)
        self.patient_dd.options = opts
        if current in opts:
            self.patient_dd.value = current  # type: ignore[misc]
        self.patient_md.content = summary

    # --- grasp ---------------------------------------------------------------------------
    def _build_grasp(self, gui: viser.GuiApi) -> None:
        self.grasp_dd = gui.add_dropdown("Grasp type", options=GRASP_TYPES,
                                         initial_value="cylinder")
        self.object_dd = gui.add_dropdown("Object", options=self._object_options("cylinder"))
        self.grasp_dd.on_update(lambda _e: self._send(rq.ChooseGrasp, grasp=self.grasp_dd.value))
        self.grasp_md = gui.add_markdown(GRASPS["cylinder"].label)
        self.preview_btn = gui.add_button("Preview in simulation", icon=viser.Icon.PLAYER_PLAY)
        self.preview_btn.on_click(lambda _e: self._send(
            rq.Preview, grasp=self.grasp_dd.value, object_name=self._object_name()))
        self.run_btn = gui.add_button("Run on glove", color="green", icon=viser.Icon.HAND_FINGER)
        self.run_btn.on_click(lambda _e: self._confirm_run())
        self.result_md = gui.add_markdown("")
        x = np.zeros(2)
        series: list[uplot.Series] = [uplot.Series(label="t (s)")]
        data = [x]
        for i, a in enumerate(ACTUATORS):
            series.append(uplot.Series(label=f"{_label(a)} planned", stroke=PLOT_COLORS[i],
                                       dash=(6, 4), width=1.5,
                                       scale="tq" if i == ROTARY else "n"))
            series.append(uplot.Series(label=f"{_label(a)} measured", stroke=PLOT_COLORS[i],
                                       width=2, scale="tq" if i == ROTARY else "n"))
            data += [np.zeros(2), np.zeros(2)]
        self.plot = gui.add_uplot(
            data=tuple(data), series=tuple(series), title="Planned (dashed) and measured force",
            scales={"x": {"time": False, "auto": True}, "n": {"auto": True},
                    "tq": {"auto": True}},
            axes=({"label": "time (s)"}, {"label": "force (N)", "scale": "n"},
                  {"label": "torque (N·m)", "scale": "tq", "side": 1}),
            aspect=1.4)

    def _object_options(self, grasp: str) -> tuple[str, ...]:
        pairs = self._objects_for(grasp)
        self._object_names = {label: name for name, label in pairs}
        return tuple(label for _, label in pairs)

    def _object_name(self) -> str:
        return self._object_names.get(self.object_dd.value, self.object_dd.value)

    def show_objects(self, grasp: str) -> None:
        self.object_dd.options = self._object_options(grasp)
        self.grasp_md.content = GRASPS[grasp].label

    def _confirm_run(self) -> None:
        grasp, obj, label = self.grasp_dd.value, self._object_name(), self.object_dd.value
        with self.client.gui.add_modal("Start the glove?") as modal:
            self.client.gui.add_markdown(
                f"The glove will close the patient's hand around the **{label}** "
                f"(**{grasp}** grasp). Check the patient is ready and the object is in the "
                "hand. **Stop** opens the glove at any time.")
            go = self.client.gui.add_button("Yes, start the glove", color="green")
            cancel = self.client.gui.add_button("Cancel")

            def start(_e: object) -> None:
                modal.close()
                self._send(rq.RunOnGlove, grasp=grasp, object_name=obj, confirmed=True)

            go.on_click(start)
            cancel.on_click(lambda _e: modal.close())

    def show_plot(self, t: np.ndarray, planned: np.ndarray, measured: np.ndarray,
                  handle: viser.GuiUplotHandle | None = None) -> None:
        """planned/measured: (N, 6) in N (linear) and N·m (thumb CMC)."""
        if not self.unlocked or len(t) < 2:
            return
        cols: list[np.ndarray] = [np.asarray(t, float)]
        for i in range(len(ACTUATORS)):
            cols += [planned[:, i].astype(float), measured[:, i].astype(float)]
        (handle or self.plot).data = tuple(cols)

    # --- glove connection and calibration ------------------------------------------------------
    def _build_glove(self, gui: viser.GuiApi) -> None:
        self.port_dd = gui.add_dropdown("Glove port", options=("emulator",),
                                        hint="'emulator' starts the firmware emulator")
        self.connect_btn = gui.add_button("Connect glove", icon=viser.Icon.PLUG_CONNECTED)
        self.connect_btn.on_click(lambda _e: self._send(rq.ConnectGlove, port=self.port_dd.value))
        self.disconnect_btn = gui.add_button("Disconnect glove")
        self.disconnect_btn.on_click(lambda _e: self._send(rq.DisconnectGlove))
        self.calibration_folder = gui.add_folder("Calibration", expand_by_default=True)
        with self.calibration_folder:
            self._build_calibration(gui)

    def _build_calibration(self, gui: viser.GuiApi) -> None:
        from app.calibration_session import PROCEDURE_LABELS, TARGETS

        self.active_cal_md = gui.add_markdown("Connect the glove to see its calibration.")
        labels = tuple(PROCEDURE_LABELS)
        self.cal_proc_dd = gui.add_dropdown("Procedure", options=labels)
        self.cal_target_dd = gui.add_dropdown("Actuator or sensor",
                                              options=TARGETS[PROCEDURE_LABELS[labels[0]]])
        self.cal_proc_dd.on_update(lambda _e: self._cal_targets())
        self.cal_start_btn = gui.add_button("Start calibration", icon=viser.Icon.RULER_MEASURE)
        self.cal_start_btn.on_click(lambda _e: self._send(
            rq.CalibrationAction, action="start",
            procedure=PROCEDURE_LABELS[self.cal_proc_dd.value], target=self.cal_target_dd.value))
        self.cal_step_md = gui.add_markdown("")
        self.cal_value = gui.add_number("Reading", 0.0, step=0.1, visible=False)
        self.cal_next_btn = gui.add_button("Next", visible=False)
        self.cal_next_btn.on_click(lambda _e: self._send(
            rq.CalibrationAction, action="next",
            value=float(self.cal_value.value) if self.cal_value.visible else None))
        self.cal_cancel_btn = gui.add_button("Cancel calibration", color="gray", visible=False)
        self.cal_cancel_btn.on_click(lambda _e: self._send(rq.CalibrationAction,
                                                            action="cancel"))
        self.cal_result_md = gui.add_markdown("")
        self.cal_plot = gui.add_uplot(
            data=(np.zeros(2), np.zeros(2), np.zeros(2)),
            series=({"label": "x"}, {"label": "measured", "stroke": "#3182bd", "width": 0,
                                     "points": {"show": True, "size": 5}},
                    {"label": "fitted", "stroke": "#e6550d", "width": 2}),
            title="Calibration: measured (dots) and fitted", scales={"x": {"time": False}},
            aspect=1.4, visible=False)
        self.cal_save_btn = gui.add_button("Save and apply", color="green", visible=False)
        self.cal_save_btn.on_click(lambda _e: self._send(rq.CalibrationAction, action="save"))

    def _cal_targets(self) -> None:
        from app.calibration_session import PROCEDURE_LABELS, TARGETS

        self.cal_target_dd.options = TARGETS[PROCEDURE_LABELS[self.cal_proc_dd.value]]

    def show_calibration_active(self, text: str) -> None:
        if self.unlocked:
            self.active_cal_md.content = text

    def show_calibration(self, state, result, error: str, saved: bool) -> None:
        """Render a procedure snapshot (glove.calibration_procedure.ProcedureState)."""
        if not self.unlocked:
            return
        from glove.calibration_procedure import InputKind, Phase

        if state is None:
            for h in (self.cal_value, self.cal_next_btn, self.cal_cancel_btn,
                      self.cal_save_btn, self.cal_plot):
                h.visible = False
            self.cal_step_md.content = error
            self.cal_result_md.content = ""
            return
        busy = not state.finished and state.expects.kind == InputKind.NONE  # the glove works
        progress = f"step {min(state.step_index, state.n_steps)} of {state.n_steps}"
        lines = [f"**{state.title}** ({progress}, {state.n_fit} fit / {state.n_validate} "
                 f"check pairs)", "", state.instruction]
        if busy:
            lines.append("\n_Working… the glove moves on its own; Cancel stops it._")
        if state.message or error:
            lines.append(f"\n**Note:** {error or state.message}")
        self.cal_step_md.content = "\n".join(lines)
        exp = state.expects
        self.cal_value.visible = exp.kind == InputKind.NUMBER
        if exp.kind == InputKind.NUMBER and exp.suggested is not None:
            self.cal_value.value = float(exp.suggested)  # type: ignore[misc]
        self.cal_next_btn.visible = not state.finished and not busy
        self.cal_next_btn.label = ("Accept this fit" if state.phase == Phase.REVIEW else
                                   "Next" if exp.kind == InputKind.NUMBER else "Done, next")
        self.cal_cancel_btn.visible = not state.finished
        self.cal_save_btn.visible = state.phase == Phase.DONE and not saved
        if result is not None:
            self.cal_result_md.content = result.summary() + ("  \n**Saved and applied.**"
                                                             if saved else "")
            pts = sorted(result.plot.points, key=lambda p: p.x)
            if len(pts) >= 2:
                x = np.array([p.x for p in pts])
                self.cal_plot.data = (x, np.array([p.measured for p in pts]),
                                      np.interp(x, result.plot.curve_x, result.plot.curve_y))
                self.cal_plot.visible = True
        else:
            self.cal_result_md.content = ""
            self.cal_plot.visible = False

    def show_ports(self, ports: Sequence[str]) -> None:
        if self.unlocked:
            self.port_dd.options = tuple(dict.fromkeys(("emulator", *ports)))

    # --- review ---------------------------------------------------------------------------
    def _build_review(self, gui: viser.GuiApi) -> None:
        self.review_md = gui.add_markdown("Choose a patient to see their sessions.")
        self.trial_dd = gui.add_dropdown("Trial", options=("—",))
        show = gui.add_button("Show trial")
        show.on_click(lambda _e: self._send(rq.ShowTrial, trial_id=self._trial_id()))
        self.replay = gui.add_slider("Replay time (s)", min=0.0, max=1.0, step=0.1,
                                     initial_value=0.0)
        self.replay.on_update(lambda _e: self._send(rq.ReplayAt, trial_id=self._trial_id(),
                                                     t_s=float(self.replay.value)))
        self.review_plot = gui.add_uplot(
            data=tuple(np.zeros(2) for _ in range(1 + 2 * len(ACTUATORS))),
            series=(uplot.Series(label="t (s)"), *(
                uplot.Series(label=f"{_label(a)} {k}", stroke=PLOT_COLORS[i],
                             dash=(6, 4) if k == "planned" else (),
                             scale="tq" if i == ROTARY else "n")
                for i, a in enumerate(ACTUATORS) for k in ("planned", "measured"))),
            title="Trial: planned (dashed) against measured force",
            scales={"x": {"time": False, "auto": True}, "n": {"auto": True},
                    "tq": {"auto": True}},
            axes=({"label": "time (s)"}, {"label": "force (N)", "scale": "n"},
                  {"label": "torque (N·m)", "scale": "tq", "side": 1}), aspect=1.4)
        self.trends_md = gui.add_markdown("")
        export = gui.add_button("Export this patient (CSV)", icon=viser.Icon.DOWNLOAD)
        export.on_click(lambda _e: self._send(rq.ExportPatient))
        self._trial_ids: dict[str, int] = {}

    def _trial_id(self) -> int:
        return self._trial_ids.get(self.trial_dd.value, 0)

    def show_review(self, summary: str, trials: dict[str, int], trends: str) -> None:
        if not self.unlocked:
            return
        self.review_md.content = summary
        self._trial_ids = dict(trials)
        opts = tuple(trials) or ("—",)
        keep = self.trial_dd.value if self.trial_dd.value in opts else opts[0]
        self.trial_dd.options = opts
        self.trial_dd.value = keep  # type: ignore[misc]
        self.trends_md.content = trends

    def show_replay_range(self, duration_s: float) -> None:
        self.replay.max = max(0.1, round(duration_s, 1))
        self.replay.value = 0.0  # type: ignore[misc]

    # --- model (display-only sliders) -------------------------------------------------------
    def _build_model(self, gui: viser.GuiApi) -> None:
        gui.add_markdown("Moves the 3D model only. It never moves the glove.")
        self._sliders = []
        lim = limits_of(self.params)
        for digit, stroke_m in zip(DIGITS, lim.stroke_max_m, strict=True):
            s = gui.add_slider(f"{digit.capitalize()} stroke (mm)", min=0.0,
                               max=round(stroke_m * 1e3, 2), step=0.05, initial_value=0.0)
            s.on_update(lambda _e: self._pose_from_sliders())
            self._sliders.append(s)
        lo, hi = lim.position_min[ROTARY], lim.position_max[ROTARY]
        self._cmc = gui.add_slider("Thumb CMC angle (deg)", min=math.degrees(lo),
                                   max=math.degrees(hi), step=0.5, initial_value=0.0)
        self._cmc.on_update(lambda _e: self._pose_from_sliders())
        self.angles_md = gui.add_markdown(joint_table(None))

    def _pose_from_sliders(self) -> None:
        self._send(rq.PoseFromSliders, strokes_mm=tuple(float(s.value) for s in self._sliders),
                   cmc_rad=math.radians(float(self._cmc.value)))

    def show_pose(self, pose: GlovePose, hand_lift_m: float = 0.0) -> None:
        if self.scene is not None:
            self.scene.show(pose, hand_lift_m)

    def show_angles(self, pose: GlovePose) -> None:
        if self.unlocked:
            self.angles_md.content = joint_table(pose)

    def notify(self, title: str, body: str,
               color: Literal["blue", "red", "orange", "green"] = "blue") -> None:
        self.client.add_notification(title, body, auto_close_seconds=6.0, color=color)


def joint_table(pose: GlovePose | None) -> str:
    rows = ["| digit | MCP ° | PIP ° | DIP/IP ° | valid |", "|---|---|---|---|---|"]
    for digit in DIGITS:
        if pose is None:
            rows.append(f"| {digit} | 0.0 | {'—' if digit == 'thumb' else '0.0'} | 0.0 | yes |")
            continue
        mcp, pip, dip = (math.degrees(a) for a in pose.joints_rad[digit])
        pip_s = "—" if digit == "thumb" else f"{pip:.1f}"
        rows.append(f"| {digit} | {mcp:.1f} | {pip_s} | {dip:.1f} | "
                    f"{'yes' if pose.valid[digit] else 'NO'} |")
    return "\n".join(rows)


def now_s() -> float:
    return time.time()
