"""The Glove tab: connect the glove, and the calibration procedures with their fit plot.

A part of `app.view.ClientView` (a mixin over `PanelBase`): it builds its widgets and
shows what the app's loop thread hands it; its callbacks only submit requests.
"""

# `# type: ignore[misc]` on `handle.value = ...`: viser's input handles declare a setter that
# mypy does not see through their generic base (it reports the property read-only).

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import viser

from app import requests as rq
from app.panels.base import PanelBase
from app.sign_in import ENGINEER_PROCEDURES
from app.state import DEMO_CALIBRATION_WORDS, NO_GLOVE_CALIBRATION_WORDS
from app.words import (
    ACTUATOR_WORDS,
    UNIT_WORDS,
    calibration_result_words,
    hand_result_words,
)
from glove.calibration_hand_fit import HandIdentification
from glove.params import DIGITS

HAND_DIGIT_LABELS: tuple[str, ...] = tuple(ACTUATOR_WORDS[d].capitalize() for d in DIGITS)


class GlovePanel(PanelBase):
    # --- glove connection and calibration ------------------------------------------------------
    def _build_glove(self, gui: viser.GuiApi) -> None:
        if self.operator is None:   # --demo: the simulation only
            gui.add_markdown("This is the demo: it runs on the simulation only, and no glove "
                             "can be connected.")
        self.port_dd = gui.add_dropdown("Glove port", options=("emulator",),
                                        hint="'emulator' starts the firmware emulator")
        self.connect_btn = gui.add_button("Connect glove", icon=viser.Icon.PLUG_CONNECTED)
        self._on_click(self.connect_btn,
                       lambda _e: self._send(rq.ConnectGlove, port=self.port_dd.value))
        self.disconnect_btn = gui.add_button("Disconnect glove")
        self._on_click(self.disconnect_btn, lambda _e: self._send(rq.DisconnectGlove))
        self.calibration_folder = gui.add_folder("Calibration", expand_by_default=True)
        with self.calibration_folder:
            self._build_calibration(gui)

    def _build_calibration(self, gui: viser.GuiApi) -> None:
        from app.calibration_session import PROCEDURE_LABELS, TARGETS

        self.active_cal_md = gui.add_markdown(
            DEMO_CALIBRATION_WORDS if self.operator is None else NO_GLOVE_CALIBRATION_WORDS)
        labels = tuple(label for label, proc in PROCEDURE_LABELS.items()
                       if self.engineer or proc not in ENGINEER_PROCEDURES)
        if not self.engineer:
            gui.add_markdown("Calibrating the glove's motors and sensors is for engineers; "
                             "here you can identify the patient's hand.")
        self.cal_proc_dd = gui.add_dropdown("Procedure", options=labels)
        self.cal_target_dd = gui.add_dropdown("Actuator or sensor",
                                              options=TARGETS[PROCEDURE_LABELS[labels[0]]])
        self._on_update(self.cal_proc_dd, lambda _e: self._cal_targets())
        self.cal_start_btn = gui.add_button("Start calibration", icon=viser.Icon.RULER_MEASURE,
                                            disabled=self.operator is None)  # --demo: no glove
        self._on_click(self.cal_start_btn, lambda _e: self._send(
            rq.CalibrationAction, action="start",
            procedure=PROCEDURE_LABELS[self.cal_proc_dd.value], target=self.cal_target_dd.value))
        self.cal_step_md = gui.add_markdown("")
        self.cal_value = gui.add_number("Reading", 0.0, step=0.1, visible=False)
        self.cal_next_btn = gui.add_button("Next", visible=False)
        self._on_click(self.cal_next_btn, lambda _e: self._send(
            rq.CalibrationAction, action="next",
            value=float(self.cal_value.value) if self.cal_value.visible else None))
        self.cal_cancel_btn = gui.add_button("Cancel calibration", color="gray", visible=False)
        self._on_click(self.cal_cancel_btn, lambda _e: self._send(rq.CalibrationAction,
                                                                  action="cancel"))
        self.cal_result_md = gui.add_markdown("")
        self.cal_detail_folder = gui.add_folder("Technical detail", expand_by_default=False,
                                                visible=False)
        with self.cal_detail_folder:
            self.cal_detail_md = gui.add_markdown("")
        self.cal_plot = gui.add_uplot(
            data=(np.zeros(2), np.zeros(2), np.zeros(2)),
            series=({"label": "x"}, {"label": "measured", "stroke": "#3182bd", "width": 0,
                                     "points": {"show": True, "size": 5}},
                    {"label": "fitted", "stroke": "#e6550d", "width": 2}),
            title="Calibration: measured (dots) and fitted", scales={"x": {"time": False}},
            aspect=1.4, visible=False)
        # The hand identification's fit: one digit's closing sweeps at a time, in a folder
        # that hides with it.
        self.hand_fit_folder = gui.add_folder("Hand fit", expand_by_default=True,
                                              visible=False)
        with self.hand_fit_folder:
            self.hand_digit_dd = gui.add_dropdown("Fit shown for", options=HAND_DIGIT_LABELS,
                                                  initial_value=HAND_DIGIT_LABELS[1])
            self._on_update(self.hand_digit_dd, lambda _e: self._show_hand_plot())
            self.hand_plot = self._hand_plot(gui)
        self._hand_result: HandIdentification | None = None
        self.cal_save_btn = gui.add_button("Save and apply", color="green", visible=False)
        self._on_click(self.cal_save_btn,
                       lambda _e: self._send(rq.CalibrationAction, action="save"))

    @staticmethod
    def _hand_plot(gui: viser.GuiApi) -> viser.GuiUplotHandle:
        return gui.add_uplot(
            data=(np.zeros(2), np.zeros(2), np.zeros(2)),
            series=({"label": "stroke"},
                    {"label": "measured (N)", "stroke": "#3182bd", "width": 0, "scale": "n",
                     "points": {"show": True, "size": 4}},
                    {"label": "fitted (N)", "stroke": "#e6550d", "width": 0, "scale": "n",
                     "points": {"show": True, "size": 3}}),
            title="Hand: force while closing, measured and fitted",
            scales={"x": {"time": False, "auto": True}, "n": {"auto": True}},
            axes=({"label": "stroke (mm)"}, {"label": "force (N)", "scale": "n"}),
            aspect=1.4)

    def _cal_targets(self) -> None:
        from app.calibration_session import PROCEDURE_LABELS, TARGETS

        self.cal_target_dd.options = TARGETS[PROCEDURE_LABELS[self.cal_proc_dd.value]]

    def show_calibration(self, state, result, error: str, saved: bool) -> None:
        """Render a procedure snapshot (glove.calibration_procedure.ProcedureState)."""
        if not self.unlocked:
            return
        from glove.calibration_procedure import InputKind, Phase

        if state is None:
            for h in (self.cal_value, self.cal_next_btn, self.cal_cancel_btn,
                      self.cal_save_btn, self.cal_plot, self.hand_fit_folder):
                h.visible = False
            self.cal_step_md.content = error
            self.cal_result_md.content = ""
            self.cal_detail_folder.visible = False
            return
        busy = not state.finished and state.expects.kind == InputKind.NONE  # the glove works
        progress = f"step {min(state.step_index, state.n_steps)} of {state.n_steps}"
        hand = state.procedure == "hand"
        counts = (f"{state.n_fit} readings" if hand else
                  f"{state.n_fit} fit / {state.n_validate} check pairs")
        # The hand's result is shown below in the therapist's words, not the fit's own.
        text = ("Check the result below: confirm to accept it, or cancel to discard it."
                if hand and state.phase == Phase.REVIEW else state.instruction)
        lines = [f"**{state.title}** ({progress}, {counts})", "", text]
        if busy:
            lines.append("\n_Working… the glove moves on its own; Cancel stops it._")
        if state.message or error:
            lines.append(f"\n**Note:** {error or state.message}")
        self.cal_step_md.content = "\n".join(lines)
        exp = state.expects
        self.cal_value.visible = exp.kind == InputKind.NUMBER
        if exp.kind == InputKind.NUMBER:
            self.cal_value.label = f"Reading ({UNIT_WORDS.get(exp.unit, exp.unit)})"
        if exp.kind == InputKind.NUMBER and exp.suggested is not None:
            self.cal_value.value = float(exp.suggested)  # type: ignore[misc]
        self.cal_next_btn.visible = not state.finished and not busy
        self.cal_next_btn.label = ("Accept this fit" if state.phase == Phase.REVIEW else
                                   "Next" if exp.kind == InputKind.NUMBER else "Done, next")
        self.cal_cancel_btn.visible = not state.finished
        self.cal_save_btn.visible = state.phase == Phase.DONE and not saved
        self.cal_save_btn.label = "Save on the patient's record" if hand else "Save and apply"
        if isinstance(result, HandIdentification):
            self._hand_result = result if result.digits else None
            self.cal_result_md.content = hand_result_words(result) + (
                "  \n**Saved on the patient's record.**" if saved else "")
            self.cal_plot.visible = self.cal_detail_folder.visible = False
            self._show_hand_plot()
        elif result is not None:
            self.hand_fit_folder.visible = False
            self.cal_result_md.content = calibration_result_words(result) + (
                "  \n**Saved and applied.**" if saved else "")
            self.cal_detail_md.content = result.summary()
            self.cal_detail_folder.visible = True
            pts = sorted(result.plot.points, key=lambda p: p.x)
            if len(pts) >= 2:
                x = np.array([p.x for p in pts])
                self.cal_plot.data = (x, np.array([p.measured for p in pts]),
                                      np.interp(x, result.plot.curve_x, result.plot.curve_y))
                self.cal_plot.axes = ({"label": result.plot.x_label},
                                      {"label": result.plot.y_label})
                self.cal_plot.visible = True
        else:
            self.cal_result_md.content = ""
            self.cal_plot.visible = self.hand_fit_folder.visible = False
            self.cal_detail_folder.visible = False

    def _show_hand_plot(self) -> None:
        """The chosen digit's closing sweeps: measured and fitted force against stroke
        (display only: the result is the one the app last showed)."""
        ident = self._hand_result
        label = self.hand_digit_dd.value
        fits = {HAND_DIGIT_LABELS[DIGITS.index(g.digit)]: g for g in ident.digits} \
            if ident is not None else {}
        g = fits.get(label)
        if g is None or len(g.plot_stroke_mm) < 2:
            self.hand_fit_folder.visible = False
            return
        order = np.argsort(g.plot_stroke_mm)
        self.hand_plot.data = (np.asarray(g.plot_stroke_mm)[order],
                               np.asarray(g.plot_measured_n)[order],
                               np.asarray(g.plot_fitted_n)[order])
        self.hand_plot.title = f"{label}: force while closing, measured and fitted"
        self.hand_fit_folder.visible = True

    def show_ports(self, ports: Sequence[str]) -> None:
        if self.unlocked:
            self.port_dd.options = tuple(dict.fromkeys(("emulator", *ports)))
