"""Grasp tab: choose a grasp and object, preview it in simulation or run it on the glove,
and follow the trial live (plot, 3D scene, recorder) until its result arrives.

A preview runs on the patient's identified hand where there is one (the store's active hand
identification, given to the simulated glove in the task), else on the default hand; the
status line, the result and the stored trial (`hand_id`) say which.

Owns the live trial's buffers. Each runner's output arrives as a `RunnerMessage`: samples
go to the recorder, the plot and the animator; safety stops and faults become alarms (glove)
or messages (simulation); the TrialResult closes the trial in the store.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from app import requests as rq
from app.core import AppCore
from app.event_words import EMULATED_EVENT_PREFIX, SIMULATION_EVENT_PREFIX
from app.handlers.calibration import CalibrationControl
from app.handlers.patients import Sessions
from app.handlers.review import Review
from app.messages import RunnerMessage
from app.runners import Runners
from app.state import Source, TrialStatus
from app.words import (
    grasp_need_words,
    object_words,
    preview_hand_words,
    result_stop_words,
    stop_words,
)
from glove.device import GraspTask
from glove.grasps import GRASP_TYPES
from policy.runner import GraspRunner, RunnerEvent, RunnerSample, TrialRequest, TrialResult
from sessions.errors import SessionStoreError
from sessions.records import HandRecord
from sim.hand_profile import hand_options
from sim.model import PatientProfile

log = logging.getLogger(__name__)

RECORD_WAIT_S = 10.0
"""How long the app waits for a trial's end to be committed before it says it is not."""

# What the therapist reads as a trial ends, by where it ran: a preview moves no glove.
RESULT_WORDS = {("glove", "completed"): "The grasp ended and the glove opened.",
                ("glove", "stopped"): "Stopped. The glove opened.",
                ("sim", "completed"): "The simulation preview ended.",
                ("sim", "stopped"): "Stopped. The simulation preview ended."}
NOT_RUN = "not run: what it was started for could not be recorded"
"""A trial opened in the store whose grasp never started (its stop reason)."""
Opened = Callable[[int], None]
"""Told a trial's id once the store has opened it, before the glove moves."""
STORE_STATUS = {"completed": "completed", "stopped": "stopped", "safety_stopped": "stopped",
                "failed": "stopped"}   # runner status -> the store's trial status


def _event_words(item: RunnerEvent) -> str:
    """A runner's safety stop or fault, as the alarm and the message say it."""
    if item.violation is not None:
        return stop_words(item.violation)
    return "The glove stopped for safety; the event log has the details."


@dataclass
class _Live:
    """The trial being shown live: buffers for the plot."""

    source: Source
    trial_id: int
    warning: str = ""   # said as it starts and again with its result
    t: list[float] = field(default_factory=list)
    planned: list[list[float]] = field(default_factory=list)
    measured: list[list[float]] = field(default_factory=list)


class Trials:
    def __init__(self, core: AppCore, runners: Runners, sessions: Sessions,
                 calibration: CalibrationControl, review: Review) -> None:
        self._core = core
        self._runners = runners
        self._sessions = sessions
        self._calibration = calibration
        self._review = review
        self._live: _Live | None = None
        # Told of every trial's end after it is stored (the exercise protocols).
        self.ended_listeners: list[Callable[[Source, TrialResult], None]] = []

    def on_choose_grasp(self, req: rq.ChooseGrasp) -> None:
        view = self._core.views.get(req.client_id)
        if view is not None and req.grasp in GRASP_TYPES:
            view.show_objects(req.grasp)

    def _check_task(self, grasp: str, obj: str) -> str | None:
        core = self._core
        if core.state.patient is None:
            return "Choose or create a patient first."
        if core.store.get_patient(core.state.patient).archived:
            return (f"{core.state.patient} is archived: restore the patient (Patient tab, "
                    "Change this patient) to run a grasp.")
        if core.state.trial.phase != "idle":
            return "A grasp is already running."
        if core.state.alarms:
            return "Acknowledge the alarm first."
        if grasp not in GRASP_TYPES or obj not in {n for n, _ in core.hub.objects_for(grasp)}:
            return f"The {object_words(obj)} is not an object for the {grasp} grasp."
        return None

    def on_preview(self, req: rq.Preview) -> None:
        core = self._core
        if not core.needs_control(req):
            return
        problem = (self.stopped_problem(req) or self._check_task(req.grasp, req.object_name)
                   or self._protocol_problem())
        if problem:
            core.set(message=problem)
            return
        assert self._runners.sim is not None, "the app was not started"
        self._start("sim", self._runners.sim, req.grasp, req.object_name, asked_at=req.made_at)

    def on_run_on_glove(self, req: rq.RunOnGlove) -> None:
        core = self._core
        if not core.needs_control(req):
            return
        problem = self.stopped_problem(req) or self._protocol_problem() or self.glove_problem(
            req.grasp, req.object_name, req.confirmed)
        if problem:
            core.set(message=problem)
            return
        self.start_on_glove(req.grasp, req.object_name, asked_at=req.made_at)

    def stopped_problem(self, req: rq.StartsMotion) -> str | None:
        """Why a start is not taken when Stop was pressed after it was asked for (it waited
        in the queue meanwhile); None otherwise."""
        if self._runners.stopped_since(req.made_at):
            return "Not started: Stop was pressed after it was asked for."
        return None

    def _protocol_problem(self) -> str | None:
        if self._core.state.protocol.active:
            return "An exercise protocol is running: wait for it to end, or press Stop."
        return None

    def glove_problem(self, grasp: str, obj: str, confirmed: bool) -> str | None:
        """Why a grasp on the glove cannot start now, in plain words; None if it can."""
        core = self._core
        problem = self._check_task(grasp, obj)
        if problem is None and not confirmed:
            problem = "Confirm before the glove moves."
        if problem is None and (self._runners.glove is None or not core.state.glove.connected):
            problem = "Connect the glove first (Glove tab)."
        if problem is None and self._calibration.running:
            problem = "A calibration is running on the glove."
        if problem is None and not core.state.calibration.valid:
            still = ", ".join(core.state.calibration.missing) or "its calibration"
            problem = f"The glove is not calibrated for grasps yet: still needed: {still} " \
                      "(Glove tab)."
        return problem

    def _preview_hand(self) -> HandRecord | None:
        """The current patient's identified hand, which a preview runs on (None: the
        default hand)."""
        core = self._core
        if core.state.patient is None:
            return None
        try:
            return core.store.active_hand(core.state.patient)
        except SessionStoreError:
            log.exception("could not read the hand of %s", core.state.patient)
            return None

    def start_on_glove(self, grasp: str, obj: str, duration_s: float | None = None, *,
                       asked_at: float, opened: Opened | None = None) -> int:
        """Start a grasp on the glove (after `glove_problem` said None); its trial id.
        `asked_at`: when the request behind it was made (`rq.StartsMotion.made_at`);
        `opened`: told the stored trial's id before the glove moves (see `_opened`)."""
        runner = self._runners.glove
        assert runner is not None, "glove_problem checks the glove is connected"
        return self._start("glove", runner, grasp, obj, duration_s, asked_at=asked_at,
                           opened=opened)

    def _opened(self, trial_id: int, opened: Opened) -> None:
        """Tell `opened` of a trial the store has opened, before its runner has it: what it
        raises (the trial's own record refused) closes the trial unrun and goes on up, so
        no grasp moves outside its record."""
        try:
            opened(trial_id)
        except BaseException:
            self._core.recorder.end_trial(trial_id, status="stopped", stop_reason=NOT_RUN)
            raise

    def _start(self, source: Source, runner: GraspRunner, grasp: str, obj: str,
               duration_s: float | None = None, *, asked_at: float,
               opened: Opened | None = None) -> int:
        core = self._core
        sid = self._sessions.ensure(source)
        controller = core.hub.controller
        seed = int(time.time() * 1000) % 1_000_000
        # A preview runs on the patient's identified hand; the glove on the patient's own.
        identified = self._preview_hand()
        patient_hand = (PatientProfile(**identified.profile) if identified is not None
                        else PatientProfile())
        hand = identified if source == "sim" else None
        options = hand_options(patient_hand) if hand is not None else {}
        self._runners.limits_changed()
        # The warning reads the table on the patient's identified hand for either source.
        need = core.hub.grasp_need(obj, patient_hand, self._runners.limits().force_max)
        warning = grasp_need_words(need, identified is not None)
        trial_id = core.recorder.start_trial(sid, grasp, obj, policy_name=controller.name,
                                             policy_version=controller.version, seed=seed,
                                             hand_id=None if hand is None else hand.id,
                                             operator=core.actor()).id
        if opened is not None:
            self._opened(trial_id, opened)
        self._live = _Live(source, trial_id, warning=warning)
        core.event_trial_id = trial_id
        cfg = core.cfg
        duration = duration_s or (cfg.trial_duration_s if source == "sim" else (
            cfg.glove_trial_duration_s or cfg.trial_duration_s))
        runner.request_trial(TrialRequest(GraspTask(grasp, obj, seed=seed, options=options),
                                          duration, trial=trial_id))
        if self._runners.stopped_since(asked_at):
            # Stop came since the checks, before the runner had the request (which clears
            # its stop): it must still stop this trial.
            runner.request_stop()
        words = ""
        if source == "sim" and core.state.patient is not None:
            words = preview_hand_words(core.state.patient, hand)
        said = " ".join(x for x in (f"Preview on {words}." if words else "", warning) if x)
        core.set(trial=TrialStatus("running", source, grasp, obj, trial_id, time.time(),
                                   hand=words),
                 message=said)
        core.animator.set_source(source, core.state.glove.kind)
        core.animator.set_object(core.hub.object_display(obj))
        return trial_id

    def on_runner(self, msg: RunnerMessage) -> None:
        item = msg.item
        if isinstance(item, RunnerSample):
            self._sample(item)
        elif isinstance(item, RunnerEvent):
            self._event(msg.source, item)
        elif isinstance(item, TrialResult):
            self._result(msg.source, item)

    def _sample(self, item: RunnerSample) -> None:
        core = self._core
        live = self._live
        if live is None or live.trial_id != item.trial:
            return
        core.recorder.record(item.trial, item.observation, item.command)
        live.t.append(item.t_s)
        live.planned.append([sp.value for sp in item.command.setpoints])
        live.measured.append(list(item.observation.force))
        core.animator.push(item)
        if len(live.t) % 2 == 0 or len(live.t) < 3:
            t = np.array(live.t)
            for v in core.views_snapshot():
                v.show_plot(t, np.array(live.planned), np.array(live.measured))

    def _event(self, source: Source, item: RunnerEvent) -> None:
        core = self._core
        if item.kind not in ("safety_stop", "fault"):
            return
        if source == "glove" and item.violation is not None and item.violation.void:
            # Only the emulated glove's simulated physics blows up: a void trial, no alarm and
            # no glove fault (the result line says it; Review's event sentence too).
            core.log_event("safety_stop", f"{EMULATED_EVENT_PREFIX}{item.detail}")
        elif source == "glove":
            core.raise_alarm(_event_words(item),
                             kind="safety_stop" if item.kind == "safety_stop" else "fault",
                             detail=item.detail)
        else:
            core.log_event("safety_stop", f"{SIMULATION_EVENT_PREFIX}{item.detail}")
            core.set(message=f"In the simulation preview: {_event_words(item)}")

    def _result(self, source: Source, item: TrialResult) -> None:
        core = self._core
        # A trial that never started ("failed": the glove did not get ready) has no peak or
        # duration: stored as none (from its samples, of which there are none), not as 0, so
        # the patient's trends do not average it in.
        ran = item.status != "failed"
        ended = core.recorder.end_trial(
            item.trial, status=STORE_STATUS.get(item.status, "stopped"), success=item.success,
            slip_m=item.slip_m, peak_force_n=item.peak_force if ran else None,
            duration_s=item.duration_s if ran else None, stop_reason=item.stop_reason)
        try:
            ended.result(timeout=RECORD_WAIT_S)
        except Exception as exc:  # noqa: BLE001 - the station must go on: say it, not hang
            # The recorder keeps a batch the database refused and tries it again; the
            # trial's state is reset below either way, so the next grasp can start.
            log.exception("trial %s: its end is not stored yet", item.trial)
            core.raise_alarm("This trial's result could not be saved to the database yet "
                             "(busy or full); the station keeps trying. Tell the engineer.",
                             detail=f"trial {item.trial}: {exc!r}")
        warning = self._live.warning if self._live is not None else ""
        self._live = None
        core.event_trial_id = None
        hand = core.state.trial.hand
        said = RESULT_WORDS.get((source, item.status), result_stop_words(item))
        said += f" It ran on {hand}." if hand else ""
        core.set(trial=TrialStatus(), result=item, result_source=source, result_hand=hand,
                 message=f"{said} {warning}".strip())
        self._review.refresh()
        for listener in self.ended_listeners:
            listener(source, item)
