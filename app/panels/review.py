"""The Review tab (sessions, trials, plot, replay, trends, export) and the Model tab.

A part of `app.view.ClientView` (a mixin over `PanelBase`): it builds its widgets and
shows what the app's loop thread hands it; its callbacks only submit requests.
"""

# `# type: ignore[misc]` on `handle.value = ...`: viser's input handles declare a setter that
# mypy does not see through their generic base (it reports the property read-only).

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import viser

from app import requests as rq
from app.panels.base import PanelBase
from app.panels.verdict import build_verdict_form
from app.replay_plot import (
    QUANTITIES,
    replay_plot_axes,
    replay_plot_data,
    replay_plot_scales,
    replay_plot_series,
)
from app.trial_plot import (
    trial_plot_axes,
    trial_plot_data,
    trial_plot_scales,
    trial_plot_series,
)
from glove.device import ACTUATORS, ROTARY
from glove.hand_pose import GlovePose
from glove.limits import DeviceLimits, limits_of
from glove.params import DIGITS


@dataclass(frozen=True)
class ReplayFrame:
    """One moment of a stored trial to show: its whole plot (t_s from the trial's start,
    planned and measured (n, 6) in N and N·m), the time `at_s`, and the glove's pose and
    fingertip forces (N) recorded then."""

    trial_id: int
    t_s: np.ndarray
    planned: np.ndarray
    measured: np.ndarray
    at_s: float
    pose: GlovePose
    fingertip_force_n: tuple[float, float]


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
        live = gui.add_button("Show the live glove", icon=viser.Icon.PLAYER_PLAY)
        self._on_click(live, lambda _e: self._send(rq.ShowLive))
        lim = limits_of(self.params)
        # Until a trial is shown: its axes over 0-1 s (not uPlot's 0-100 for an empty x)
        # and the limit line, no digit's line.
        empty = np.full((2, len(ACTUATORS)), np.nan)
        self.review_plot = gui.add_uplot(
            data=trial_plot_data(np.array([0.0, 1.0]), empty, empty, lim, 0.0),
            series=trial_plot_series(lim), title="Trial: planned (dashed) against measured force",
            scales=trial_plot_scales(lim), axes=trial_plot_axes(lim), legend={"live": False},
            aspect=1.2)
        self._build_comparison(gui, lim)
        self.review_verdict = build_verdict_form(self, gui, "Your verdict on this glove trial",
                                                 prefix="Verdict: ")
        self.session_dd = gui.add_dropdown("Session", options=("—",),
                                           hint="Its events and alarms are listed below")
        self._on_update(self.session_dd, lambda _e: self._send(
            rq.ShowSessionEvents, session_id=self.session_id()))
        events = gui.add_button("Show its events and alarms", icon=viser.Icon.LIST)
        self._on_click(events, lambda _e: self._send(
            rq.ShowSessionEvents, session_id=self.session_id()))
        self.events_md = gui.add_markdown("")
        self.events_folder = gui.add_folder("Technical detail of these events",
                                            expand_by_default=False, visible=False)
        with self.events_folder:
            self.events_tech_md = gui.add_markdown("")
        self._session_ids: dict[str, int] = {}
        self.trends_md = gui.add_markdown("")
        export = gui.add_button("Export this patient (CSV)", icon=viser.Icon.DOWNLOAD)
        self._on_click(export, lambda _e: self._send(rq.ExportPatient))
        report = gui.add_button("Progress report (printable page)", icon=viser.Icon.FILE_REPORT)
        self._on_click(report, lambda _e: self._send(rq.ProgressReport))
        self._trial_ids: dict[str, int] = {}

    def _build_comparison(self, gui: viser.GuiApi, lim: DeviceLimits) -> None:
        """A glove trial beside its replay in the simulation (shown with a glove trial)."""
        self.comparison_folder = gui.add_folder("The glove against its simulation",
                                                visible=False)
        titles = {"stroke": "Stroke: glove (solid) against simulation (dashed)",
                  "force": "Force: glove (solid) against simulation (dashed)"}
        self.comparison_plots = {}
        with self.comparison_folder:
            self.comparison_md = gui.add_markdown("")
            empty = np.full((2, len(ACTUATORS)), np.nan)
            for q in QUANTITIES:
                self.comparison_plots[q] = gui.add_uplot(
                    data=replay_plot_data(np.array([0.0, 1.0]), empty, empty, q),
                    series=replay_plot_series(q), title=titles[q],
                    scales=replay_plot_scales(lim, q), axes=replay_plot_axes(q),
                    legend={"live": False}, aspect=1.4)

    def show_comparison(self, words: str, t_s: np.ndarray,
                        glove: dict[str, np.ndarray] | None = None,
                        simulation: dict[str, np.ndarray] | None = None) -> None:
        """A glove trial against its replay: the words, and per quantity ("stroke" in m,
        "force" in N; (n, 6)) the glove's and the simulation's, or only words (why there is
        no comparison) when they are None; empty words hide it (a preview)."""
        if not self.unlocked:
            return
        self.comparison_md.content = words
        for q, plot in self.comparison_plots.items():
            plot.visible = glove is not None
            if glove is not None and simulation is not None:
                plot.data = replay_plot_data(t_s, glove[q], simulation[q], q)
        self.comparison_folder.visible = bool(words)

    def offer_review_verdict(self, trial_id: int | None, said: str = "") -> None:
        """The verdict form for the glove trial shown (any glove trial, however old), with
        what was stored for it; hidden for a preview."""
        if self.unlocked:
            self.review_verdict.offer(trial_id, said)

    def _trial_id(self) -> int:
        return self._trial_ids.get(self.trial_dd.value, 0)

    def session_id(self) -> int:
        return self._session_ids.get(self.session_dd.value, 0)

    def show_review(self, summary: str, trials: dict[str, int], trends: str,
                    sessions: dict[str, int] | None = None) -> None:
        """The patient's sessions, trials (labels -> ids), trends; `sessions` (labels ->
        ids, newest first) for the events' dropdown, whose choice stays if still offered."""
        if not self.unlocked:
            return
        self.review_md.content = summary
        self._trial_ids = dict(trials)
        opts = tuple(trials) or ("—",)
        keep = self.trial_dd.value if self.trial_dd.value in opts else opts[0]
        self.trial_dd.options = opts
        self.trial_dd.value = keep  # type: ignore[misc]
        self._session_ids = dict(sessions or {})
        s_opts = tuple(self._session_ids) or ("—",)
        s_keep = self.session_dd.value if self.session_dd.value in s_opts else s_opts[0]
        self.session_dd.options = s_opts
        self.session_dd.value = s_keep  # type: ignore[misc]
        self.trends_md.content = trends

    def show_events(self, title: str, plain: str, technical: str) -> None:
        """A session's events and alarms in plain words; the stored lines in a folder."""
        if not self.unlocked:
            return
        self.events_md.content = f"**{title}**\n\n{plain}"
        self.events_tech_md.content = technical
        self.events_folder.visible = bool(technical)

    def show_replay_range(self, duration_s: float) -> None:
        self.replay.max = max(0.1, round(duration_s, 1))
        self.replay.value = 0.0  # type: ignore[misc]

    def show_replay(self, frame: ReplayFrame, *, pose_scene: bool = True) -> None:
        """A stored trial as it was at one time: the plot's cursor there, and (`pose_scene`)
        the 3D glove posed from its recorded strokes, held from the live view until
        `show_live`."""
        if not self.unlocked:
            return
        lim = limits_of(self.params)
        self.review_plot.data = trial_plot_data(frame.t_s, frame.planned, frame.measured,
                                                lim, frame.at_s)
        if self.scene is not None and pose_scene:
            # The label names the trial, not the time (the slider shows that), so it
            # stays still while the replay moves.
            self.scene.hold(f"Showing: REPLAY of stored trial #{frame.trial_id} "
                            "(the object is not shown)")
            self.scene.show_object(None, live=False)
            self.scene.show(frame.pose, live=False)
            self.scene.show_contact(frame.fingertip_force_n, lim.fsr_force_max_n, live=False)

    def show_live(self) -> None:
        """Give the 3D view back to the live glove (its label at once, its pose at the
        live view's next draw)."""
        if self.scene is not None:
            self.scene.release()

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
        """A pose as the live view would draw it (a new browser's first)."""
        if self.scene is not None:
            self.scene.show(pose, hand_lift_m)

    def show_model_pose(self, pose: GlovePose, *, pose_scene: bool = True) -> None:
        """The Model tab's pose: held from the live view, which would otherwise put the
        connected glove's pose back at its next draw (not while `pose_scene` is False)."""
        if self.scene is not None and pose_scene:
            self.scene.hold("Showing: the Model tab's sliders (the glove does not move)")
            self.scene.show(pose, live=False)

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
