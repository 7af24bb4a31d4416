"""The ExoGlove browser app: state, the request loop, and what each request does.

Threads: viser's pool runs widget callbacks, which only enqueue Requests; this module's loop
thread is the only code that changes AppState, talks to the store and builds views; each
GraspRunner thread owns its device; the Recorder thread owns its database connection; the
animator thread pushes interpolated poses to the scenes at 30 Hz.
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from app import requests as rq
from app.access import AccessGate
from app.animator import Animator
from app.devices import DeviceHub
from app.server import start_server
from app.state import Alarm, AppState, CalibrationStatus, GloveStatus, TrialStatus
from app.view import ClientView
from glove.device import ACTUATORS, N_ACTUATORS, Fault, GraspTask
from glove.grasps import GRASP_TYPES
from glove.hand_pose import glove_pose
from glove.params import DIGITS, GloveParams, default_params, load_params
from glove.realtime import tune_interpreter_for_latency
from policy.runner import (
    GraspRunner,
    RunnerCfg,
    RunnerEvent,
    RunnerSample,
    TrialRequest,
    TrialResult,
)
from policy.safety import SafetyLimits
from sessions.errors import SessionStoreError
from sessions.recorder import Recorder
from sessions.store import SessionStore

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class AppConfig:
    host: str = "127.0.0.1"
    port: int = 8080
    params_path: str | None = None
    db_path: str = str(Path("~/.local/share/exoglove/sessions.db").expanduser())
    glove: str | None = None              # connect at start: "emulator" or a serial port
    access_code: str | None = field(default=None, repr=False)
    operator: str = "therapist"
    trial_duration_s: float = 4.0         # one grasp (the environment's episode, 4 s)
    glove_trial_duration_s: float | None = None   # on the glove; None: trial_duration_s
    export_dir: str = str(Path("~/exoglove-exports").expanduser())
    policy_path: str | None = None
    realtime: bool = True

    def validate(self) -> None:
        if not 1 <= self.port <= 65535:
            raise ValueError(f"port must be in 1..65535, got {self.port}")
        if not self.host:
            raise ValueError("host must not be empty")
        if not 0.5 <= self.trial_duration_s <= 60.0:
            raise ValueError(f"trial_duration_s must be in [0.5, 60], got {self.trial_duration_s}")
        if not self.operator.strip() or len(self.operator) > 64:
            raise ValueError("operator must be 1-64 characters")


@dataclass
class _Live:
    """The trial being shown live: buffers for the plot and the scene."""

    source: str
    session_trial: int | None
    t: list[float] = field(default_factory=list)
    planned: list[list[float]] = field(default_factory=list)
    measured: list[list[float]] = field(default_factory=list)


class ExoGloveApp:
    def __init__(self, cfg: AppConfig) -> None:
        cfg.validate()
        self.cfg = cfg
        self.params: GloveParams = load_params(cfg.params_path) if cfg.params_path \
            else default_params()
        self.gate = AccessGate.for_host(cfg.host, cfg.access_code)
        self._requests: queue.Queue[object] = queue.Queue()
        self._stop = threading.Event()
        self._lock = threading.Lock()
        self.state = AppState()
        self.views: dict[int, ClientView] = {}
        Path(cfg.db_path).expanduser().parent.mkdir(parents=True, exist_ok=True)
        self.store = SessionStore(cfg.db_path)
        self.recorder = Recorder(self.store)
        self.hub = DeviceHub(self.params, cfg.policy_path)
        self._alarm_seq = 0
        self._live: _Live | None = None
        self._calibration = None
        self._calibration_saved = False
        self._session_key: tuple[str, str] | None = None
        self._replay_cache: tuple[int, object] | None = None
        self._trial_source: str | None = None
        self.stop_clicked_at: float | None = None
        self.server = start_server(cfg.host, cfg.port)
        self.animator = Animator(self.params, self._views_snapshot)
        self.sim_runner = self._make_runner(self.hub.sim_device(), "sim")
        self.glove_runner: GraspRunner | None = None
        self.state = self.state.with_(policy=f"{self.hub.controller.name} "
                                             f"{self.hub.controller.version}")
        self.server.on_client_connect(lambda c: self.submit(rq.ClientJoined(c.client_id, c)))
        self.server.on_client_disconnect(lambda c: self.submit(rq.ClientLeft(c.client_id)))
        self._thread = threading.Thread(target=self._loop, name="exoglove-app", daemon=True)
        self._ticker = threading.Thread(target=self._tick_loop, name="exoglove-tick",
                                        daemon=True)
        if cfg.glove:
            self.submit(rq.ConnectGlove(client_id=-1, port=cfg.glove))

    # --- lifecycle -------------------------------------------------------------------------
    @property
    def port(self) -> int:
        return self.server.get_port()

    def submit(self, request: object) -> None:
        self._requests.put(request)

    def start(self) -> ExoGloveApp:
        self._thread.start()
        self._ticker.start()
        self.animator.start()
        return self

    def stop(self) -> None:
        self._stop.set()
        self._requests.put(None)
        self._thread.join(timeout=5.0)
        self.animator.close()
        for runner in (self.sim_runner, self.glove_runner):
            if runner is not None:
                runner.request_stop()
                runner.wait_idle(5.0)
                runner.close()
        self.hub.close()
        self._end_session()
        self.recorder.close()
        self.store.close()
        self.server.stop()

    def wait_idle(self, timeout_s: float = 10.0) -> bool:
        """Block until every queued request has been handled (tests)."""
        done = threading.Event()
        self.submit(done)
        return done.wait(timeout_s)

    def _tick_loop(self) -> None:
        while not self._stop.wait(TICK_S):
            self.submit(_Tick())

    def _on__Tick(self, req: _Tick) -> None:
        """Watch the glove link: a lost link raises an alarm the operator must acknowledge."""
        del req
        dev = self.hub.glove
        why = getattr(dev, "lost_reason", None) if dev is not None else None
        if why and self.state.glove.connected:
            g = self.state.glove
            self._set(glove=GloveStatus(g.kind, g.port, False, g.identity, g.firmware,
                                        f"link lost: {why}"))
            if self.glove_runner is not None:
                self.glove_runner.request_stop()
            self.raise_alarm(f"The glove link was lost ({why}). The glove's own watchdog "
                             "opens it within 0.3 s. Check the cable, then reconnect.",
                             kind="link_lost")

    def _views_snapshot(self) -> list[ClientView]:
        with self._lock:
            return [v for v in self.views.values() if v.unlocked]

    def _make_runner(self, device, source: str) -> GraspRunner:
        limits = self._limits()
        runner = GraspRunner(device, self.hub.controller, limits,
                             RunnerCfg(period_s=device.control_period_s,
                                       realtime=self.cfg.realtime))
        runner.add_listener(lambda item, s=source: self.submit(("runner", s, item)))
        return runner

    def _limits(self) -> SafetyLimits:
        patient = None
        if self.state.patient:
            try:
                p = self.store.get_patient(self.state.patient)
                patient = tuple(p.force_limit(a) for a in ACTUATORS)
            except SessionStoreError:
                patient = None
        return SafetyLimits.for_device(self.params, patient)

    # --- the loop ------------------------------------------------------------------------------
    def _loop(self) -> None:
        while not self._stop.is_set():
            req = self._requests.get()
            if req is None:
                continue
            if isinstance(req, threading.Event):
                req.set()
                continue
            try:
                self._handle(req)
            except Exception as exc:  # one failed request must not stop the app
                log.exception("request %r failed", req)
                self._set(message=f"Could not do that: {exc}")

    def _set(self, **changes: object) -> None:
        with self._lock:
            self.state = self.state.with_(**changes)
            views = [v for v in self.views.values() if v.unlocked]
        for v in views:
            v.show_state(self.state)

    def _handle(self, req: object) -> None:
        if isinstance(req, tuple) and req and req[0] == "runner":
            self._on_runner(req[1], req[2])
            return
        if isinstance(req, tuple) and req and req[0] == "calibration":
            self._on_calibration_update(req[1])
            return
        handler = getattr(self, f"_on_{type(req).__name__}", None)
        if handler is None:
            raise TypeError(f"unknown request {req!r}")
        if isinstance(req, rq.Request) and req.client_id >= 0:
            view = self.views.get(req.client_id)
            if not isinstance(req, rq.Unlock | rq.ClientJoined | rq.ClientLeft) and (
                    view is None or not view.unlocked):
                return   # a locked browser can change nothing
        handler(req)

    def _needs_control(self, req: rq.Request) -> bool:
        if req.client_id < 0 or self.state.controller == req.client_id:
            return True
        self._set(message="Another browser has control. Press 'Take control' first.")
        return False

    # --- clients and access ------------------------------------------------------------------
    def _on_ClientJoined(self, req: rq.ClientJoined) -> None:
        client = req.handle
        view = ClientView(client, self.params, self.submit, self.hub.objects_for,
                          locked=self.gate.required, stop_now=self.request_stop_now)
        with self._lock:
            self.views[req.client_id] = view
        if not self.gate.required:
            self._populate(view)

    def _on_ClientLeft(self, req: rq.ClientLeft) -> None:
        with self._lock:
            self.views.pop(req.client_id, None)
        if self.state.controller == req.client_id:
            # Documented rule: a grasp never runs unattended. If the browser in control goes
            # away mid-trial, the trial is stopped and the glove opens.
            if self.state.trial.phase == "running":
                self._stop_all("the controlling browser disconnected")
                self._log_event("operator_action", "browser in control disconnected: "
                                                   "trial stopped")
            self._set(controller=None)

    def _on_Unlock(self, req: rq.Unlock) -> None:
        view = self.views.get(req.client_id)
        if view is None or view.unlocked:
            return
        if self.gate.check(req.client_id, req.code):
            view.build()
            self._populate(view)
            log.info("browser %d unlocked", req.client_id)
        else:
            view.refuse_code()
            log.warning("browser %d entered a wrong access code", req.client_id)

    def _populate(self, view: ClientView) -> None:
        """Bring a new (or reconnected) browser up to the current state."""
        if self.state.controller is None:
            self._set(controller=view.id)
        view.show_state(self.state)
        view.show_ports(self.hub.list_ports())
        self._refresh_patients([view])
        self._refresh_review([view])
        view.show_pose(glove_pose(self.params, {}))
        if self.state.glove.connected:
            view.show_calibration_active(self._calibration_table(self.state.glove.identity))
        if self._calibration is not None:
            st = self._calibration.proc.state
            view.show_calibration(st, None, "", self._calibration_saved)
        self.animator.refresh()

    def _on_TakeControl(self, req: rq.TakeControl) -> None:
        self._set(controller=req.client_id, message="")
        self._log_event("operator_action", f"browser {req.client_id} took control")

    # --- stop and alarms ---------------------------------------------------------------------
    def _on_Stop(self, req: rq.Stop) -> None:
        self._stop_all(f"Stop pressed in browser {req.client_id}")

    def request_stop_now(self) -> None:
        """Stop from any thread: reaches both runners at once, bypassing the queue."""
        self.stop_clicked_at = time.monotonic()
        self.sim_runner.request_stop()
        if self.glove_runner is not None:
            self.glove_runner.request_stop()

    def _stop_all(self, why: str) -> None:
        self.request_stop_now()
        if self.state.trial.phase == "running":
            self._set(trial=replace(self.state.trial, phase="stopping"),
                      message=f"Stopping: {why}")
        self._log_event("operator_action", f"stop: {why}")

    def raise_alarm(self, message: str, kind: str = "fault") -> None:
        self._alarm_seq += 1
        event_id = self._log_event(kind, message)
        self._set(alarms=(*self.state.alarms, Alarm(self._alarm_seq, message,
                                                    event_id=event_id)))
        for v in self._views_snapshot():
            v.notify("Alarm", message, color="red")

    def _on_AcknowledgeAlarm(self, req: rq.AcknowledgeAlarm) -> None:
        alarms = tuple(a for a in self.state.alarms if a.id != req.alarm_id)
        gone = [a for a in self.state.alarms if a.id == req.alarm_id]
        for a in gone:
            if a.event_id is not None:
                try:
                    self.store.acknowledge_event(a.event_id, self.cfg.operator)
                except SessionStoreError:
                    log.exception("could not mark event acknowledged")
            self._log_event("operator_action", f"alarm acknowledged: {a.message}")
        self._set(alarms=alarms, message="")

    def _log_event(self, kind: str, detail: str) -> int | None:
        if self.state.session_id is None:
            log.info("event (no session yet) %s: %s", kind, detail)
            return None
        trial = self._live.session_trial if self._live else None
        ev = self.store.log_event(self.state.session_id, kind, detail, trial_id=trial)
        return ev.id

    # --- patients ------------------------------------------------------------------------------
    def _on_CreatePatient(self, req: rq.CreatePatient) -> None:
        if not self._needs_control(req):
            return
        limits = dict(zip(ACTUATORS, req.force_limits, strict=True)) if req.force_limits else None
        try:
            self.store.create_patient(req.code, req.hand_side, notes=req.notes,
                                      force_limits=limits)
        except SessionStoreError as exc:
            self._set(message=f"Patient not created: {exc}")
            return
        self._select_patient(req.code)
        self._set(message=f"Patient {req.code} created.")

    def _on_SelectPatient(self, req: rq.SelectPatient) -> None:
        if not self._needs_control(req):
            return
        if self.state.trial.phase != "idle":
            self._set(message="Wait for the grasp to end before changing patient.")
            return
        try:
            self.store.get_patient(req.code)
        except SessionStoreError as exc:
            self._set(message=f"No such patient: {exc}")
            return
        self._select_patient(req.code)

    def _select_patient(self, code: str) -> None:
        self._end_session()
        self._set(patient=code, session_id=None)
        self._limits_changed()
        self._refresh_patients()
        self._refresh_review()

    def _limits_changed(self) -> None:
        limits = self._limits()
        for runner in (self.sim_runner, self.glove_runner):
            if runner is not None:
                runner.limits = limits

    def _refresh_patients(self, views: list[ClientView] | None = None) -> None:
        codes = [p.code for p in self.store.list_patients()]
        summary = ""
        if self.state.patient:
            p = self.store.get_patient(self.state.patient)
            lim = ", ".join(f"{a} {p.force_limit(a):g}" for a in ACTUATORS)
            summary = (f"**{p.code}** ({p.hand_side} hand). Force limits: {lim}.  \n"
                       f"Notes: {p.notes or '—'}")
        for v in views or self._views_snapshot():
            v.show_patients(codes, self.state.patient, summary)

    # --- sessions --------------------------------------------------------------------------------
    def _ensure_session(self, source: str) -> int:
        if self.state.patient is None:
            raise ValueError("choose a patient first")
        kind = "sim" if source == "sim" else self.state.glove.kind
        key = (self.state.patient, kind)
        if self.state.session_id is not None and self._session_key == key:
            return self.state.session_id
        self._end_session()
        info = self.hub.sim_info() if source == "sim" else self.hub.glove_info()
        self.store.register_glove(info.identity, info.firmware_version)
        session = self.store.start_session(self.state.patient, info.identity,
                                           operator=self.cfg.operator,
                                           device_kind=kind if kind != "none" else "sim")
        self._session_key = key
        self._set(session_id=session.id)
        return session.id

    def _end_session(self) -> None:
        sid = self.state.session_id
        if sid is not None:
            try:
                self.recorder.flush()
                self.store.end_session(sid)
            except SessionStoreError:
                log.exception("could not end session %s", sid)
            self.state = self.state.with_(session_id=None)

    # --- grasps ----------------------------------------------------------------------------------
    def _on_ChooseGrasp(self, req: rq.ChooseGrasp) -> None:
        view = self.views.get(req.client_id)
        if view is not None and req.grasp in GRASP_TYPES:
            view.show_objects(req.grasp)

    def _check_task(self, grasp: str, obj: str) -> str | None:
        if self.state.patient is None:
            return "Choose or create a patient first."
        if self.state.trial.phase != "idle":
            return "A grasp is already running."
        if self.state.alarms:
            return "Acknowledge the alarm first."
        if grasp not in GRASP_TYPES or obj not in {n for n, _ in self.hub.objects_for(grasp)}:
            return f"'{obj}' is not an object for the {grasp} grasp."
        return None

    def _on_Preview(self, req: rq.Preview) -> None:
        if not self._needs_control(req):
            return
        problem = self._check_task(req.grasp, req.object_name)
        if problem:
            self._set(message=problem)
            return
        self._start_trial("sim", self.sim_runner, req.grasp, req.object_name)

    def _on_RunOnGlove(self, req: rq.RunOnGlove) -> None:
        if not self._needs_control(req):
            return
        problem = self._check_task(req.grasp, req.object_name)
        if problem is None and not req.confirmed:
            problem = "Confirm before the glove moves."
        if problem is None and (self.glove_runner is None or not self.state.glove.connected):
            problem = "Connect the glove first (Glove tab)."
        if problem is None and self._calibration is not None and not self._calibration.finished:
            problem = "A calibration is running on the glove."
        if problem is None and not self.state.calibration.valid:
            problem = "The glove has no valid calibration: calibrate it first (Glove tab)."
        if problem:
            self._set(message=problem)
            return
        assert self.glove_runner is not None
        self._start_trial("glove", self.glove_runner, req.grasp, req.object_name)

    def _start_trial(self, source: str, runner: GraspRunner, grasp: str, obj: str) -> None:
        sid = self._ensure_session(source)
        controller = self.hub.controller
        seed = int(time.time() * 1000) % 1_000_000
        trial_id = self.recorder.start_trial(sid, grasp, obj, policy_name=controller.name,
                                             policy_version=controller.version, seed=seed).id
        self._live = _Live(source, trial_id)
        self._limits_changed()
        duration = self.cfg.trial_duration_s if source == "sim" else (
            self.cfg.glove_trial_duration_s or self.cfg.trial_duration_s)
        runner.request_trial(TrialRequest(GraspTask(grasp, obj, seed=seed), duration,
                                          trial=trial_id))
        self._set(trial=TrialStatus("running", source, grasp, obj, trial_id, time.time()),
                  message="")
        self.animator.set_source(source)
        self.animator.set_object(self.hub.object_display(obj))

    def _on_runner(self, source: str, item: object) -> None:
        live = self._live
        if isinstance(item, RunnerSample):
            if live is None or live.session_trial != item.trial:
                return
            self.recorder.record(item.trial, item.observation, item.command)
            live.t.append(item.t_s)
            live.planned.append([sp.value for sp in item.command.setpoints])
            live.measured.append(list(item.observation.force))
            self.animator.push(item)
            if len(live.t) % 2 == 0 or len(live.t) < 3:
                t = np.array(live.t)
                for v in self._views_snapshot():
                    v.show_plot(t, np.array(live.planned), np.array(live.measured))
        elif isinstance(item, RunnerEvent):
            if item.kind in ("safety_stop", "fault"):
                if source == "glove":
                    self.raise_alarm(f"The glove stopped: {item.detail}",
                                     kind="safety_stop" if item.kind == "safety_stop"
                                     else "fault")
                else:
                    self._log_event("safety_stop", f"simulation: {item.detail}")
                    self._set(message=f"Simulation stopped: {item.detail}")
        elif isinstance(item, TrialResult):
            self.recorder.end_trial(item.trial, status=_store_status(item.status),
                                    success=item.success, slip_m=item.slip_m,
                                    peak_force_n=item.peak_force, duration_s=item.duration_s,
                                    stop_reason=item.stop_reason).result(timeout=10.0)
            self._live = None
            done = {"completed": "The grasp ended and the glove opened.",
                    "stopped": "Stopped. The glove opened.",
                    "safety_stopped": f"Stopped for safety: {item.stop_reason}",
                    "failed": f"The grasp could not start: {item.stop_reason}"}
            self._set(trial=TrialStatus(), result=item, result_source=source,
                      message=done.get(item.status, ""))
            self._refresh_review()

    # --- glove connection -------------------------------------------------------------------------
    def _on_ConnectGlove(self, req: rq.ConnectGlove) -> None:
        if not self._needs_control(req):
            return
        if self.state.trial.phase != "idle":
            self._set(message="Wait for the grasp to end.")
            return
        self._disconnect_glove()
        try:
            device, status = self.hub.connect_glove(req.port)
        except (OSError, RuntimeError, ValueError) as exc:
            self._set(glove=GloveStatus(detail=str(exc)), message=f"Could not connect: {exc}")
            return
        self.store.register_glove(status.identity, status.firmware)
        applied: list[str] = []
        try:
            applied = self._apply_calibrations(device, status.identity)
        except (SessionStoreError, RuntimeError, ValueError) as exc:
            self.raise_alarm(f"The stored calibration could not be sent to the glove: {exc}")
        self.glove_runner = self._make_runner(device, "glove")
        self._set(glove=status, message=f"Glove connected on {status.port}. It will not move "
                                        "until you start a grasp."
                                        + (f" Calibration sent: {len(applied)} table(s)."
                                           if applied else ""),
                  calibration=self._calibration_status(status.identity))
        for v in self._views_snapshot():
            v.show_calibration_active(self._calibration_table(status.identity))
        self._log_event("operator_action", f"glove connected on {status.port}")
        if device.observation().faults & Fault.RESET:
            self._log_event("fault", f"glove {status.identity} reports RESET: its firmware "
                                     "restarted since it was last connected (it comes back "
                                     "disarmed; stored calibrations were sent again)")
            self._set(message=self.state.message + " Its firmware restarted since it was "
                                                   "last connected.")

    def _on_DisconnectGlove(self, req: rq.DisconnectGlove) -> None:
        if not self._needs_control(req):
            return
        self._disconnect_glove()
        self._set(glove=GloveStatus(), calibration=CalibrationStatus())

    def _disconnect_glove(self) -> None:
        if self._calibration is not None:
            self._calibration.close()
            self._calibration = None
        if self.glove_runner is not None:
            self.glove_runner.request_stop()
            self.glove_runner.wait_idle(5.0)
            self.glove_runner.close()
            self.glove_runner = None
        self.hub.disconnect_glove()

    def _calibration_status(self, identity: str) -> CalibrationStatus:
        """Valid when the linear actuators have a current->force calibration (digits without
        their own use the middle finger's, as the paper calibrated the middle finger for all
        five identical motors) and the thumb CMC has its current->torque calibration."""
        from glove.calibration_procedure import describe_active

        try:
            active = self.store.active_calibrations(identity)
        except SessionStoreError:
            return CalibrationStatus()
        entries = describe_active(active)
        if not entries:
            return CalibrationStatus("none")
        force = [e for e in entries if e.kind == "current_force"]
        torque = [e for e in entries if e.kind == "current_torque"]
        missing = ([] if force else ["actuator force"]) + ([] if torque else ["thumb torque"])
        parts = [f"{k.replace('_', ' ')} v{active[k].version}" for k in sorted(active)]
        label = ", ".join(parts) + (f" — missing: {', '.join(missing)}" if missing else "")
        used = force + torque
        oldest = min(_epoch(e.calibrated_at) for e in used) if used else None
        return CalibrationStatus(label, oldest, not missing)

    def _apply_calibrations(self, device, identity: str) -> list[str]:
        """Send the active tables to the firmware; linear digits without their own
        current->force table get the middle finger's (else any calibrated digit's)."""
        from glove.calibration_procedure import apply_calibrations, apply_table

        active = self.store.active_calibrations(identity)
        applied = apply_calibrations(device, active)
        force = active.get("current_force")
        own = dict(force.coefficients.get("actuators", {})) if force is not None else {}
        if own:
            donor = own.get("middle") or next(iter(own.values()))
            for i, digit in enumerate(DIGITS):
                if digit not in own:
                    apply_table(device, i, tuple(donor["table_x"]), tuple(donor["table_y"]))
                    applied.append(f"current_force:{digit} (shared) v{force.version}")
        return applied

    def _calibration_table(self, identity: str) -> str:
        from app.state import age_words
        from glove.calibration_procedure import describe_active

        try:
            entries = describe_active(self.store.active_calibrations(identity))
        except SessionStoreError:
            entries = []
        if not entries:
            return "This glove has no calibration yet: run the procedures below."
        rows = ["| what | for | version | held-out MAPE | age |", "|---|---|---|---|---|"]
        for e in entries:
            mape = "—" if e.mape_pct is None else f"{e.mape_pct:.1f} %"
            rows.append(f"| {e.kind.replace('_', ' ')} | {e.target} | v{e.version} | {mape} | "
                        f"{age_words(_epoch(e.calibrated_at))} |")
        return "\n".join(rows)

    # --- review ----------------------------------------------------------------------------------
    def _refresh_review(self, views: list[ClientView] | None = None) -> None:
        from sessions.review import patient_sessions, patient_trends

        if not self.state.patient:
            return
        sessions = patient_sessions(self.store, self.state.patient)
        trials: dict[str, int] = {}
        lines = [f"**{self.state.patient}**: {len(sessions)} session(s)"]
        for s in sessions:
            lines.append(f"- session {s.session.id} ({s.session.device_kind}), "
                         f"{s.session.started_at[:16]}: {len(s.trials)} trial(s), "
                         f"{s.n_success} successful")
            for t in s.trials:
                tr = t.trial
                mark = {True: "success", False: "no success", None: "—"}[tr.success]
                trials[f"#{tr.id} {tr.grasp_type}/{tr.object_name} · {s.session.device_kind} · "
                       f"{tr.status} · {mark}"] = tr.id
        trends = patient_trends(self.store, self.state.patient)
        rows = ["| grasp | session | success | peak force N |", "|---|---|---|---|"]
        for p in trends:
            rows.append(f"| {p.grasp_type} | {p.session_id} | {p.success_rate:.0%} | "
                        f"{(p.mean_peak_force_n or 0):.2f} |")
        for v in views or self._views_snapshot():
            v.show_review("\n".join(lines), trials, "\n".join(rows) if trends else "")

    def _on_ShowTrial(self, req: rq.ShowTrial) -> None:
        from sessions.review import trial_samples

        view = self.views.get(req.client_id)
        if view is None or req.trial_id <= 0:
            return
        s = trial_samples(self.store, req.trial_id)
        if len(s.t_s) < 2:
            view.notify("Review", "This trial has no samples.")
            return
        view.show_plot(s.t_rel_s, s.planned, s.measured, handle=view.review_plot)
        view.show_replay_range(float(s.t_rel_s[-1]))
        self._replay_cache = (req.trial_id, s)
        self._on_ReplayAt(rq.ReplayAt(req.client_id, req.trial_id, 0.0))

    def _on_ReplayAt(self, req: rq.ReplayAt) -> None:
        from sessions.review import trial_samples

        view = self.views.get(req.client_id)
        if view is None or req.trial_id <= 0:
            return
        cache = self._replay_cache
        if cache is None or cache[0] != req.trial_id:
            cache = (req.trial_id, trial_samples(self.store, req.trial_id))
            self._replay_cache = cache
        s = cache[1]
        if len(s.t_s) == 0:
            return
        k = int(np.clip(np.searchsorted(s.t_rel_s, req.t_s), 0, len(s.t_s) - 1))
        strokes = {d: float(s.position[k, i]) * 1e3 for i, d in enumerate(DIGITS)}
        view.show_pose(glove_pose(self.params, strokes, float(s.position[k, N_ACTUATORS - 1])))

    def _on_ExportPatient(self, req: rq.ExportPatient) -> None:
        from sessions.export import export

        view = self.views.get(req.client_id)
        if view is None or not self.state.patient:
            return
        self.recorder.flush()
        out = Path(self.cfg.export_dir).expanduser() / f"{self.state.patient}-{int(time.time())}"
        files = export(self.store, out, patient_code=self.state.patient)
        view.notify("Export", f"Saved {len(files)} file(s) to {out}")
        for f in files:
            p = Path(f)
            view.client.send_file_download(p.name, p.read_bytes())

    def _on_PoseFromSliders(self, req: rq.PoseFromSliders) -> None:
        view = self.views.get(req.client_id)
        if view is None:
            return
        pose = glove_pose(self.params, dict(zip(DIGITS, req.strokes_mm, strict=True)),
                          req.cmc_rad)
        view.show_pose(pose)
        view.show_angles(pose)
        self.last_model_pose = pose

    # --- calibration -------------------------------------------------------------------------
    def _on_CalibrationAction(self, req: rq.CalibrationAction) -> None:
        if not self._needs_control(req):
            return
        cal = self._calibration
        if req.action == "start":
            problem = None
            if self.hub.glove is None or not self.state.glove.connected:
                problem = "Connect the glove first."
            elif self.state.trial.phase != "idle":
                problem = "Wait for the grasp to end."
            elif cal is not None and not cal.finished:
                problem = "A calibration is already running."
            if problem:
                self._set(message=problem)
                return
            from app.calibration_session import CalibrationSession

            self._calibration_saved = False
            self._calibration = CalibrationSession(
                req.procedure, req.target, self.hub.glove, self.state.glove.kind == "emulator",
                lambda u: self.submit(("calibration", u)))
            self._log_event("operator_action", f"calibration started: {req.procedure} "
                                               f"{req.target}")
        elif cal is None:
            self._set(message="No calibration is running.")
        elif req.action == "next":
            cal.answer(req.value)
        elif req.action == "cancel":
            cal.cancel()
            self._log_event("operator_action", "calibration cancelled")
        elif req.action == "save":
            g = self.state.glove
            rec = cal.proc.save(self.store, g.identity, self.cfg.operator, g.firmware)
            self._apply_calibrations(self.hub.glove, g.identity)
            self._calibration_saved = True
            self._log_event("operator_action", f"calibration saved and applied: {rec.kind} "
                                               f"v{rec.version} ({cal.proc.target})")
            self._set(calibration=self._calibration_status(g.identity),
                      message=f"Calibration {rec.kind} v{rec.version} saved and applied.")
            self._on_calibration_update(None)

    def _on_calibration_update(self, update) -> None:
        cal = self._calibration
        if cal is None:
            return
        state = update.state if update is not None else cal.proc.state
        result = update.result if update is not None else None
        if result is None:
            try:
                result = cal.proc.result()
            except ValueError:
                result = None
        error = update.error if update is not None else ""
        for v in self._views_snapshot():
            v.show_calibration(state, result, error, self._calibration_saved)


TICK_S = 0.25


@dataclass(frozen=True)
class _Tick:
    pass


def _store_status(runner_status: str) -> str:
    return {"completed": "completed", "stopped": "stopped", "safety_stopped": "stopped",
            "failed": "stopped"}.get(runner_status, "stopped")


def _epoch(iso: str) -> float:
    from datetime import datetime

    return datetime.fromisoformat(iso.replace("Z", "+00:00")).timestamp()


def run_app(cfg: AppConfig) -> None:
    app = ExoGloveApp(cfg)
    tune_interpreter_for_latency()
    app.start()
    print(f"ExoGlove running at http://{cfg.host}:{app.port}  (Ctrl+C to stop)", flush=True)
    try:
        threading.Event().wait()
    finally:
        app.stop()

