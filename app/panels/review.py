"""The Review tab (sessions, trials, plot, replay, trends, export) and the Model tab.

A part of `app.view.ClientView` (a mixin over `PanelBase`): it builds its widgets and
shows what the app's loop thread hands it; its callbacks only submit requests.
"""

# `# type: ignore[misc]` on `handle.value = ...`: viser's input handles declare a setter that
# mypy does not see through their generic base (it reports the property read-only).

from __future__ import annotations

import math

import numpy as np
import viser
from viser import uplot

from app import requests as rq
from app.panels.base import PLOT_COLORS, PanelBase
from app.words import actuator_label
from glove.device import ACTUATORS, ROTARY
from glove.hand_pose import GlovePose
from glove.limits import limits_of
from glove.params import DIGITS


class ReviewPanel(PanelBase):
    # --- review ---------------------------------------------------------------------------
    def _build_review(self, gui: viser.GuiApi) -> None:
        self.review_md = gui.add_markdown("Choose a patient to see their sessions.")
        self.trial_dd = gui.add_dropdown("Trial", options=("—",))
        show = gui.add_button("Show trial")
        self._on_click(show, lambda _e: self._send(rq.ShowTrial, trial_id=self._trial_id()))
        self.replay = gui.add_slider("Replay time (s)", min=0.0, max=1.0, step=0.1,
                                     initial_value=0.0)
        self._on_update(self.replay, lambda _e: self._send(
            rq.ReplayAt, trial_id=self._trial_id(), t_s=float(self.replay.value)))
        self.review_plot = gui.add_uplot(
            data=tuple(np.zeros(2) for _ in range(1 + 2 * len(ACTUATORS))),
            series=(uplot.Series(label="t (s)"), *(
                uplot.Series(label=f"{actuator_label(a)} {k}", stroke=PLOT_COLORS[i],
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
        self._on_click(export, lambda _e: self._send(rq.ExportPatient))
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
            self._on_update(s, lambda _e: self._pose_from_sliders())
            self._sliders.append(s)
        lo, hi = lim.position_min[ROTARY], lim.position_max[ROTARY]
        self._cmc = gui.add_slider("Thumb CMC angle (deg)", min=math.degrees(lo),
                                   max=math.degrees(hi), step=0.5, initial_value=0.0)
        self._on_update(self._cmc, lambda _e: self._pose_from_sliders())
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
