"""Review and Model tabs: a patient's sessions and trends, a trial's plot and replay, the
CSV export, and the display-only sliders that pose the 3D glove from the kinematics.

Owns the replay cache (the trial last shown, so scrubbing the slider reads the store once)
and the last model pose (what the Model tab shows; the browser test reads it).
"""

from __future__ import annotations

import io
import logging
import math
import re
import tempfile
import time
import zipfile
from datetime import datetime
from pathlib import Path

import numpy as np

from app import requests as rq
from app.core import AppCore
from app.event_words import events_table
from app.panels.review import ReplayFrame
from app.report import progress_report_html, report_name
from app.trial_replay import TrialReplay, replay_trial
from app.view import ClientView
from app.words import (
    device_kind_words,
    divergence_trend_words,
    divergence_words,
    local_time_words,
    object_words,
    preview_hand_words,
    trial_status_words,
)
from glove.device import N_ACTUATORS, DeviceError
from glove.hand_pose import GlovePose, glove_pose
from glove.params import DIGITS, GloveParams
from policy.runner import TrialResult
from sessions.errors import SessionStoreError
from sessions.records import HandRecord, Session
from sessions.review import SessionSummary, TrendPoint, TrialSamples, TrialSummary, is_void
from sessions.store import SessionStore

log = logging.getLogger(__name__)

OUTCOME_WORDS = {"held": "held", "partly": "partly held", "dropped": "dropped"}


def trend_rows(points: list[TrendPoint]) -> str:
    """The trends as two tables, previews and trials on a glove apart: a preview is judged
    by the simulation, a glove trial by the therapist's verdict (and, on the emulator, also
    by its physics)."""
    sim = [p for p in points if p.device_kind == "sim"]
    glove = [p for p in points if p.device_kind != "sim"]
    out = []
    if glove:
        out += ["**Trials on the glove**", "",
                "| grasp | session | trials | held (your verdict) | partly | not judged | "
                "peak force N |", "|---|---|---|---|---|---|---|"]
        for p in glove:
            held = "—" if not p.n_judged else f"{p.n_held} ({p.held_rate:.0%})"
            out.append(f"| {p.grasp_type} | {p.session_id} | {p.n_trials} | {held} | "
                       f"{p.n_partly} | {p.n_trials - p.n_judged} | "
                       f"{(p.mean_peak_force_n or 0):.2f} |")
    if sim:
        out += ["", "**Previews in simulation**", "",
                "| grasp | session | previews | success (simulation) | peak force N |",
                "|---|---|---|---|---|"]
        for p in sim:
            out.append(f"| {p.grasp_type} | {p.session_id} | {p.n_trials} | "
                       f"{p.success_rate:.0%} | {(p.mean_peak_force_n or 0):.2f} |")
    return "\n".join(out)


def export_name(patient: str, at_epoch_s: float) -> str:
    """The download's file name: the patient's code (characters a file name may not hold
    become "_") and the local date and time, e.g. P-0042-2026-12-17-0915.zip."""
    code = re.sub(r"[^A-Za-z0-9._-]", "_", patient) or "patient"
    return f"{code}-{datetime.fromtimestamp(at_epoch_s):%Y-%m-%d-%H%M}.zip"


def export_zip(store: SessionStore, patient: str, folder: str, *, exported_by: str) -> bytes:
    """The patient's CSV export (sessions.export) as a zip whose files sit in `folder`, its
    manifest naming who exported it."""
    from sessions.export import export

    buffer = io.BytesIO()
    with tempfile.TemporaryDirectory(prefix="exoglove-export-") as tmp:
        files = export(store, Path(tmp) / "export", patient_code=patient,
                       exported_by=exported_by)
        with zipfile.ZipFile(buffer, "w", compression=zipfile.ZIP_DEFLATED) as z:
            for path in files.values():
                z.write(path, f"{folder}/{path.name}")
    return buffer.getvalue()


STATION_EVENTS_ID = -1
STATION_EVENTS_LABEL = "the station's own (outside any session)"
"""The Review tab's entry for the events filed outside any session: alarms before a
patient's first grasp, the glove's link and calibrations while no session was on it."""


def session_label(session: Session) -> str:
    """A session as the Review tab names it, with who opened it: "session 3, emulated glove,
    17 Dec 2026, 09:15, T. Therapist"."""
    return (f"session {session.id}, {device_kind_words(session.device_kind)}, "
            f"{local_time_words(session.started_at)}, {session.operator}")


def replay_frame(params: GloveParams, s: TrialSamples, at_s: float) -> ReplayFrame:
    """A stored trial at `at_s` s from its start (clipped to it; not finite: its start):
    the pose and fingertip forces of the last sample at or before then."""
    t = s.t_rel_s
    at = float(np.clip(at_s, t[0], t[-1])) if math.isfinite(at_s) else float(t[0])
    k = int(np.clip(np.searchsorted(t, at, side="right") - 1, 0, len(t) - 1))
    strokes = {d: float(s.position[k, i]) * 1e3 for i, d in enumerate(DIGITS)}
    pose = glove_pose(params, strokes, float(s.position[k, N_ACTUATORS - 1]))
    tips = (float(s.fingertip_force_n[k, 0]), float(s.fingertip_force_n[k, 1]))
    return ReplayFrame(s.trial_id, t, s.planned, s.measured, at, pose, tips)


def session_line(s: SessionSummary) -> str:
    """A session in the Review tab's list: its trials and how many held. A real glove judges
    no grasp, so on the glove the therapist's verdicts count (a simulation judges its own)."""
    n_void = sum(is_void(t.trial.stop_reason) for t in s.trials)
    held = (f"{s.n_held} held by your verdict ({s.n_judged} judged)"
            if s.session.device_kind != "sim" else f"{s.n_success} successful")
    return (f"{session_label(s.session)}: {len(s.trials)} trial(s), {held}"
            + (f", {n_void} void" if n_void else ""))


def trial_mark(s: SessionSummary, t: TrialSummary) -> str:
    """How a trial ended, for its entry in the list: the verdict on the glove."""
    if s.session.device_kind != "sim":
        return "not judged" if t.verdict is None else VERDICT_MARKS.get(t.verdict, t.verdict)
    return {True: "success", False: "no success", None: "—"}[t.trial.success]


VERDICT_MARKS = {"held": "held", "partly": "partly held", "dropped": "dropped"}


class Review:
    def __init__(self, core: AppCore) -> None:
        self._core = core
        self._replay_cache: TrialSamples | None = None
        self._comparison: TrialReplay | None = None   # the glove trial last compared
        self._to_compare: list[int] = []               # glove trials ended while busy
        self.last_model_pose: GlovePose | None = None

    def refresh(self, views: list[ClientView] | None = None) -> None:
        """Show the current patient's sessions, trials and trends."""
        from sessions.review import patient_sessions, patient_trends

        core = self._core
        patient = core.state.patient
        if not patient:
            return
        sessions = patient_sessions(core.store, patient)
        trials: dict[str, int] = {}
        lines = [f"**{patient}**: {len(sessions)} session(s)"]
        for s in sessions:
            lines.append(f"- {session_line(s)}")
            for t in s.trials:
                tr = t.trial
                mark = trial_mark(s, t)
                # Who ran it, where it was not the one who opened the session.
                by = f" · {tr.operator}" if tr.operator not in (None, s.session.operator) \
                    else ""
                trials[f"#{tr.id} {tr.grasp_type} grasp, {object_words(tr.object_name)} · "
                       f"{device_kind_words(s.session.device_kind)} · "
                       f"{trial_status_words(tr.status, tr.stop_reason)} · {mark}{by}"] = tr.id
        by_label = {session_label(s.session): s.session.id for s in reversed(sessions)} or {
            "—": 0}                                   # first: the patient's, or "No session yet"
        by_label[STATION_EVENTS_LABEL] = STATION_EVENTS_ID
        trends = "\n\n".join(x for x in (
            trend_rows(patient_trends(core.store, patient)),
            divergence_trend_words(core.store.divergence_trend(patient))) if x)
        for v in views or core.views_snapshot():
            v.show_review("\n".join(lines), trials, trends, by_label)
            self._show_events(v, v.session_id())

    def on_session_events(self, req: rq.ShowSessionEvents) -> None:
        """List one of the patient's sessions' events and alarms for the browser that asked."""
        view = self._core.views.get(req.client_id)
        if view is not None:
            self._show_events(view, req.session_id)

    def _show_events(self, view: ClientView, session_id: int) -> None:
        from sessions.review import session_events, station_events

        if session_id == STATION_EVENTS_ID:
            plain, technical = events_table(station_events(self._core.store), dated=True)
            view.show_events(f"Events and alarms: {STATION_EVENTS_LABEL}", plain, technical)
            return
        if session_id <= 0:
            view.show_events("Events and alarms", "No session yet.", "")
            return
        session = self._core.store.get_session(session_id)
        plain, technical = events_table(session_events(self._core.store, session_id))
        view.show_events(f"Events and alarms: {session_label(session)}", plain, technical)

    def on_verdict(self, req: rq.RecordVerdict) -> None:
        """Store the therapist's verdict on a glove trial and count it in the trends."""
        core = self._core
        if not core.needs_control(req):
            return
        if req.outcome == "":
            core.set(message="Verdict not saved: choose what the object did (held, partly "
                             "held or dropped).")
            return
        try:
            trial = core.store.get_trial(req.trial_id)
            session = core.store.get_session(trial.session_id)
            if session.device_kind == "sim":
                raise SessionStoreError("a preview in simulation is judged by the "
                                        "simulation; verdicts are for trials on the glove")
            verdict = core.store.record_verdict(
                req.trial_id, req.outcome, judged_by=core.actor(req.client_id),
                pain=req.pain,
                fatigue=req.fatigue, note=req.note)
        except SessionStoreError as exc:
            core.set(message=f"Verdict not saved: {exc}")
            return
        words = OUTCOME_WORDS[verdict.outcome]
        core.log_event("operator_action", f"verdict on trial {trial.id}: {verdict.outcome}"
                                          f" (pain {verdict.pain}, fatigue {verdict.fatigue})",
                       by=req.client_id, of_trial=(trial.session_id, trial.id))
        core.set(message=f"Verdict saved for this glove trial: {words}.")
        for v in core.views_snapshot():
            if v.review_verdict.trial_id == trial.id:
                v.offer_review_verdict(trial.id, self._stored_verdict_words(trial.id))
        self.refresh()

    def on_show_trial(self, req: rq.ShowTrial) -> None:
        """Plot a stored trial planned against measured (Fig. 10) and pose its first sample."""
        from sessions.review import trial_samples

        view = self._core.views.get(req.client_id)
        if view is None or req.trial_id <= 0:
            return
        s = trial_samples(self._core.store, req.trial_id)
        if len(s.t_s) < 2:
            view.notify("Review", "This trial has no samples.")
            return
        view.show_replay_range(float(s.t_rel_s[-1]))
        self._replay_cache = s
        self.on_replay_at(rq.ReplayAt(req.client_id, req.trial_id, 0.0))
        glove = self._is_glove_trial(req.trial_id)
        view.offer_review_verdict(req.trial_id if glove else None,
                                  self._stored_verdict_words(req.trial_id) if glove else "")
        self._show_comparison(view, req.trial_id, glove)

    def _is_glove_trial(self, trial_id: int) -> bool:
        store = self._core.store
        return store.get_session(store.get_trial(trial_id).session_id).device_kind != "sim"

    def _stored_verdict_words(self, trial_id: int) -> str:
        v = self._core.store.verdict(trial_id)
        if v is None:
            return "No verdict on this trial yet."
        scores = "".join(f", {name} {x}/10" for name, x in (("pain", v.pain),
                                                            ("fatigue", v.fatigue))
                         if x is not None)
        return (f"Your verdict: {OUTCOME_WORDS[v.outcome]}{scores} ({v.judged_by}, "
                f"{local_time_words(v.judged_at)}). Saving again replaces it.")

    # --- the glove against its simulation (issue 19) -------------------------------------
    def on_trial_ended(self, source: str, result: TrialResult) -> None:
        """After a grasp on the glove, replay it in the simulation and store how far the two
        departed; while a protocol is under way, once it has ended. A void trial (the
        emulator's physics blew up) has nothing to compare."""
        if source == "glove" and not result.void:
            self._to_compare.append(result.trial)
        if self._core.state.grasping or not self._to_compare:
            return
        pending, self._to_compare = self._to_compare, []
        for trial_id in pending:
            try:
                self._compare(trial_id, self._active_hand())
            except (SessionStoreError, DeviceError, ValueError) as exc:
                log.info("trial %d not compared with its simulation: %s", trial_id, exc)
        self.refresh()

    def _active_hand(self) -> HandRecord | None:
        patient = self._core.state.patient
        return None if patient is None else self._core.store.active_hand(patient)

    def _compare(self, trial_id: int, hand: HandRecord | None) -> TrialReplay:
        self._core.recorder.flush()
        self._comparison = replay_trial(self._core.store, trial_id, self._core.params, hand)
        return self._comparison

    def _show_comparison(self, view: ClientView, trial_id: int, glove: bool) -> None:
        """A glove trial beside its replay in the simulation, on the hand its stored
        figures used (the patient's active hand if none are stored yet); nothing for a
        preview."""
        core = self._core
        if not glove:
            view.show_comparison("", np.empty(0))
            return
        c = self._comparison
        if c is None or c.trial_id != trial_id:
            if core.state.grasping:
                view.show_comparison("The comparison with the simulation is shown once the "
                                     "grasp (or the protocol) has ended.", np.empty(0))
                return
            stored = core.store.trial_divergence(trial_id)
            try:
                if stored is None:
                    hand = self._active_hand()
                elif stored.hand_id is None:
                    hand = None
                else:
                    hand = core.store.get_hand_identification(stored.hand_id)
                c = self._compare(trial_id, hand)
            except (SessionStoreError, DeviceError, ValueError) as exc:
                view.show_comparison(f"No comparison with the simulation: {exc}.",
                                     np.empty(0))
                return
        patient = core.state.patient or "this patient"
        view.show_comparison(
            divergence_words(c.divergence, preview_hand_words(patient, c.hand)), c.t_s,
            {"stroke": c.glove_position, "force": c.glove_force},
            {"stroke": c.replay.position, "force": c.replay.force})

    def on_replay_at(self, req: rq.ReplayAt) -> None:
        """Show a stored trial `t_s` into it: the plot's cursor there, and the 3D glove
        posed from the strokes recorded then (the live view gives way until Show the live
        glove, or until a trial starts; while one runs, the 3D view stays live)."""
        from sessions.review import trial_samples

        view = self._core.views.get(req.client_id)
        if view is None or req.trial_id <= 0:
            return
        s = self._replay_cache
        if s is None or s.trial_id != req.trial_id:
            s = self._replay_cache = trial_samples(self._core.store, req.trial_id)
        if len(s.t_s) < 2:
            return
        view.show_replay(replay_frame(self._core.params, s, req.t_s),
                         pose_scene=self._scene_is_free(view))

    def _scene_is_free(self, view: ClientView) -> bool:
        """While a grasp runs, every 3D view shows it live: a replay or the Model tab moves
        only its own plot and numbers, and says why."""
        if self._core.state.trial.phase == "idle":
            return True
        view.notify("Review", "The 3D view keeps showing the grasp while it runs; the "
                              "replay poses the glove once the grasp has ended.")
        return False

    def on_show_live(self, req: rq.ShowLive) -> None:
        """Give a browser's 3D view back to the live glove, drawn as it is now."""
        core = self._core
        view = core.views.get(req.client_id)
        if view is None:
            return
        view.show_live()
        if core.animator.has_frame:
            core.animator.refresh()
        else:
            view.show_pose(glove_pose(core.params, {}))

    def _patient_asker(self, client_id: int) -> tuple[ClientView, str] | None:
        """The browser that asked for the chosen patient's records, and that patient, with
        every sample recorded so far in the store; None if either is gone."""
        view = self._core.views.get(client_id)
        patient = self._core.state.patient
        if view is None or not patient:
            return None
        self._core.recorder.flush()
        return view, patient

    def on_export(self, req: rq.ExportPatient) -> None:
        """Send the patient's records to the browser that asked, as one zip of CSV tables
        (sessions.export: one file per table, their columns' units, a manifest). The files
        are written to a private temporary folder, zipped in memory and deleted: the
        download is the export, no copy of the patient's data stays on the server."""
        core = self._core
        asker = self._patient_asker(req.client_id)
        if asker is None:
            return
        view, patient = asker
        name = export_name(patient, time.time())
        payload = export_zip(core.store, patient, name.removesuffix(".zip"),
                             exported_by=core.actor(req.client_id))
        view.client.send_file_download(name, payload, save_immediately=True)
        view.notify("Export", f"{name} is downloading to this computer (the browser's "
                              "downloads): the patient's sessions, trials and samples as "
                              "tables that open in a spreadsheet.", color="green")
        core.log_event("operator_action", f"patient {patient} exported to a browser as "
                                          f"{name} ({len(payload)} bytes)", by=req.client_id)

    def on_progress_report(self, req: rq.ProgressReport) -> None:
        """Send the patient's progress report (app/report.py) to the browser that asked, as
        an HTML page it opens and prints; like the export, no copy stays on the server."""
        from sessions.db import utc_now
        from sessions.progress import patient_progress

        core = self._core
        asker = self._patient_asker(req.client_id)
        if asker is None:
            return
        view, patient = asker
        page = progress_report_html(core.store.get_patient(patient),
                                    patient_progress(core.store, patient),
                                    made_by=core.actor(req.client_id), made_at_utc=utc_now())
        name = report_name(patient, time.time())
        view.client.send_file_download(name, page.encode("utf-8"), save_immediately=True)
        view.notify("Progress report", f"{name} is downloading to this computer: open it "
                                       "in the browser to read or print it.", color="green")
        core.log_event("operator_action", f"patient {patient} progress report sent to a "
                                          f"browser as {name}", by=req.client_id)

    def on_pose(self, req: rq.PoseFromSliders) -> None:
        """Model tab: pose the glove from the stroke sliders (display only, nothing moves)."""
        view = self._core.views.get(req.client_id)
        if view is None:
            return
        pose = glove_pose(self._core.params, dict(zip(DIGITS, req.strokes_mm, strict=True)),
                          req.cmc_rad)
        view.show_model_pose(pose, pose_scene=self._scene_is_free(view))
        view.show_angles(pose)
        self.last_model_pose = pose
