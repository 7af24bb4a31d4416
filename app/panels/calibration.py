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
from app.words import calibration_result_words


class GlovePanel(PanelBase):
    # --- glove connection and calibration ------------------------------------------------------
    def _build_glove(self, gui: viser.GuiApi) -> None:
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

        self.active_cal_md = gui.add_markdown("Connect the glove to see its calibration.")
        labels = tuple(PROCEDURE_LABELS)
        self.cal_proc_dd = gui.add_dropdown("Procedure", options=labels)
        self.cal_target_dd = gui.add_dropdown("Actuator or sensor",
                                              options=TARGETS[PROCEDURE_LABELS[labels[0]]])
        self._on_update(self.cal_proc_dd, lambda _e: self._cal_targets())
        self.cal_start_btn = gui.add_button("Start calibration", icon=viser.Icon.RULER_MEASURE)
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
        self.cal_save_btn = gui.add_button("Save and apply", color="green", visible=False)
        self._on_click(self.cal_save_btn,
                       lambda _e: self._send(rq.CalibrationAction, action="save"))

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
                      self.cal_save_btn, self.cal_plot):
                h.visible = False
            self.cal_step_md.content = error
            self.cal_result_md.content = ""
            self.cal_detail_folder.visible = False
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
            self.cal_detail_folder.visible = False
            self.cal_plot.visible = False

    def show_ports(self, ports: Sequence[str]) -> None:
        if self.unlocked:
            self.port_dd.options = tuple(dict.fromkeys(("emulator", *ports)))
