"""GraspRunner: drives any GloveDevice with a controller at a fixed rate, safely.

One thread owns the device. Requests (start a trial, stop) arrive through methods that only
set events or enqueue; the loop checks the stop event before every command, so a stop takes
effect within one control period. Every sample and event goes to the listeners (the app,
the recorder); listeners must be quick and must not block.
"""

from __future__ import annotations

import logging
import math
import queue
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

from glove.device import (
    ACTUATORS,
    N_ACTUATORS,
    ROTARY,
    STOP_FAULTS,
    Command,
    DeviceError,
    Fault,
    GloveDevice,
    GraspTask,
    Mode,
    Observation,
    ObservesLatest,
    PlantFaultError,
    ReportsGraspOutcome,
    SnapshotsScene,
)
from glove.limits import TRIAL_S, default_limits
from glove.realtime import CONTROL_NICE, collector_paused, raise_priority
from policy.safety import (
    AcceptsForceLimits,
    SafetyLimits,
    Violation,
    check_command,
    check_observation,
    finger_over_limit,
)

log = logging.getLogger(__name__)


class Controller(Protocol):
    """Maps observations to commands: the DDPG policy, the scripted baseline, a hold. One
    that is also `policy.safety.AcceptsForceLimits` is given the runner's force limits
    before each trial."""

    name: str
    version: str

    def reset(self, task: GraspTask) -> None: ...

    def __call__(self, obs: Observation) -> Command: ...


@dataclass(frozen=True)
class RunnerSample:
    trial: int
    t_s: float                 # since trial start
    observation: Observation
    command: Command           # what was sent this period (planned forces)
    scene: object | None = None   # device-specific scene snapshot (sim: object pose), if any


@dataclass(frozen=True)
class RunnerEvent:
    trial: int | None
    t_s: float
    kind: str                  # trial_started, trial_ended, safety_stop, operator_stop, fault
    detail: str = ""
    violation: Violation | None = None   # safety_stop and fault: what stopped it


@dataclass(frozen=True)
class TrialResult:
    trial: int
    task: GraspTask
    status: str                # completed, stopped, safety_stopped, failed
    success: bool | None       # None where the device cannot judge (hardware) or void
    peak_force: float          # largest linear actuator force measured, N
    slip_m: float | None
    duration_s: float
    stop_reason: str = ""      # the technical line, stored with the trial
    stop: Violation | None = None   # safety_stopped: the facts behind stop_reason
    peak_over_limit: float = 0.0
    """The largest finger force measured, over its own digit's limit in force then
    (`policy.safety.finger_over_limit`; every reading that makes `peak_force`)."""

    @property
    def void(self) -> bool:
        """The device's simulated physics blew up (`PlantFaultError`): the trial tells nothing
        about the grasp, the hand or the glove, and its success is no judgement (None)."""
        return self.stop is not None and self.stop.void


@dataclass(frozen=True)
class TrialRequest:
    task: GraspTask
    duration_s: float = TRIAL_S
    trial: int = 0


@dataclass
class _Counters:
    periods: int = 0
    deadline_misses: int = 0
    max_lateness_s: float = 0.0


@dataclass(frozen=True)
class RunnerCfg:
    period_s: float = field(default_factory=lambda: default_limits().control_period_s)
    """The control period: one telemetry period of the device (paper: 10 Hz)."""
    realtime: bool = True          # pace the loop to wall time (False: as fast as possible)
    release_timeout_s: float = 5.0
    """After a stop, how long the runner watches a glove open (a full stroke opens in about
    3.2 s at the 5 mm/s release speed; the firmware flags a release that cannot move after 1 s)."""
    nice: int | None = CONTROL_NICE  # the control thread's niceness (None: leave it)


Listener = Callable[[object], None]

_OPEN_MARGIN = tuple(0.03 if i == ROTARY else 0.0005 for i in range(N_ACTUATORS))
"""An actuator this near its open end (m; the thumb's rotation, rad) counts as open."""


def _stalled_opening(obs: Observation, low: tuple[float, ...]) -> int | None:
    """The actuator whose release stalled: the one not open that is not opening (under half
    its release speed; the others still open at it). None where that is not one actuator
    (several stalled at once, or one stalled too near open to tell from a finished one)."""
    release = default_limits().release_speed
    stuck = [i for i, (x, lo, m) in enumerate(zip(obs.position, low, _OPEN_MARGIN, strict=True))
             if x > lo + m and obs.speed[i] > -0.5 * release[i]]
    return stuck[0] if len(stuck) == 1 else None


class GraspRunner:
    """Runs one trial at a time on `device` in its own thread."""

    def __init__(self, device: GloveDevice, controller: Controller, limits: SafetyLimits,
                 cfg: RunnerCfg | None = None, listeners: list[Listener] | None = None) -> None:
        cfg = cfg or RunnerCfg()
        if not (math.isfinite(cfg.period_s) and 0.001 <= cfg.period_s <= 1.0):
            raise ValueError(f"period_s must be in [0.001, 1.0], got {cfg.period_s}")
        if cfg.nice is not None and not -20 <= cfg.nice <= 19:
            raise ValueError(f"nice must be in -20..19 or None, got {cfg.nice}")
        self.device = device
        self.controller = controller
        self.limits = limits
        self.cfg = cfg
        self._listeners: list[Listener] = list(listeners or [])
        self._requests: queue.Queue[TrialRequest | None] = queue.Queue()
        self._stop_trial = threading.Event()
        self._shutdown = threading.Event()
        self._busy = threading.Event()
        self.counters = _Counters()
        self.last_result: TrialResult | None = None
        self.last_stop_command_at: float | None = None   # monotonic time of the last stop
        self.stop_requested_period: int | None = None
        """`counters.periods` when the last stop was requested."""
        self.last_stop_period: int | None = None
        """`counters.periods` when the last stop was commanded: at most one more than
        `stop_requested_period` (the loop checks for a stop before every command)."""
        self._snapshot_failed = False
        self._thread = threading.Thread(target=self._loop, name="grasp-runner", daemon=True)
        self._thread.start()

    # --- requests (any thread) ---------------------------------------------------------
    def add_listener(self, listener: Listener) -> None:
        self._listeners.append(listener)

    def request_trial(self, request: TrialRequest) -> None:
        self._stop_trial.clear()
        self._requests.put(request)

    def request_stop(self) -> None:
        """Stop the running trial: the next period commands release instead of the policy."""
        self.stop_requested_period = self.counters.periods
        self._stop_trial.set()

    @property
    def busy(self) -> bool:
        return self._busy.is_set() or not self._requests.empty()

    def wait_idle(self, timeout_s: float = 30.0) -> bool:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if not self.busy:
                return True
            time.sleep(0.01)
        return False

    def close(self) -> None:
        self._stop_trial.set()
        self._shutdown.set()
        self._requests.put(None)
        self._thread.join(timeout=5.0)

    # --- the loop (runner thread only) ---------------------------------------------------
    def _emit(self, item: object) -> None:
        for listener in self._listeners:
            try:
                listener(item)
            except Exception:  # a broken listener must never stop the glove's control
                log.exception("runner listener failed")

    def _loop(self) -> None:
        if self.cfg.realtime and self.cfg.nice is not None:
            raise_priority(self.cfg.nice)
        while not self._shutdown.is_set():
            req = self._requests.get()
            if req is None:
                continue
            self._busy.set()
            try:
                try:
                    self.last_result = self._run_trial(req)
                except Exception as exc:  # noqa: BLE001 - the thread must outlive any bug
                    self.last_result = self._software_stop(req, exc)
                self._emit(self.last_result)
            finally:
                self._busy.clear()

    def _software_stop(self, req: TrialRequest, exc: Exception) -> TrialResult:
        """The last line of defence: an error the trial did not catch (a bug in the runner,
        the controller or a device). The glove is told to stop, the trial ends as a safety
        stop saying so, and the runner keeps serving requests, Stop included."""
        log.exception("grasp runner: trial %s ended on an uncaught error", req.trial)
        v = Violation("software", f"uncaught error in the grasp runner: {exc!r}")
        self._safe_stop(req.trial, 0.0, "fault", f"{v.kind}: {v.detail}", v)
        self._emit(RunnerEvent(req.trial, 0.0, "trial_ended", "safety_stopped"))
        return TrialResult(req.trial, req.task, "safety_stopped", None, 0.0, None, 0.0,
                           f"{v.kind}: {v.detail}", v)

    def _safe_stop(self, trial: int, t: float, kind: str, detail: str,
                   violation: Violation | None = None) -> Observation | None:
        # The glove first, the telling after: whoever hears the event (the app's log, its
        # store, every browser) may take a while on a loaded machine, and the glove's watchdog
        # would meanwhile see a silent host.
        self.last_stop_command_at = time.monotonic()
        self.last_stop_period = self.counters.periods
        try:
            obs: Observation | None = self.device.stop()
            failed: DeviceError | None = None
        except DeviceError as exc:
            obs, failed = None, exc
        self._emit(RunnerEvent(trial, t, kind, detail, violation))
        if failed is not None:
            self._emit(RunnerEvent(trial, t, "fault", f"stop failed: {failed}",
                                   Violation("device", f"stop failed: {failed}")))
        return obs

    def _watch_release(self, trial: int, t: float, before: Fault) -> Violation | None:
        """After a stop, watch a glove whose actuators open in real time until every one is
        open (or `release_timeout_s`): a stop-fault that appears meanwhile (STALL: an
        actuator that cannot open, a seized lead screw) is a safety stop the operator must
        see, since the patient's hand may be held. Returns its reason, None if it opened.
        The simulation opens within its stop() and is not watched."""
        if not self.cfg.realtime or not isinstance(self.device, ObservesLatest):
            return None
        low = self.limits.position_min
        deadline = time.monotonic() + self.cfg.release_timeout_s
        while time.monotonic() < deadline:
            try:
                latest = self.device.observation()
            except DeviceError:
                return None   # the link is gone: its loss is reported on its own
            new = latest.faults & STOP_FAULTS & ~before & ~Fault.LINK_LOST
            if new:
                # STALL: an actuator that cannot open; HEARTBEAT_TIMEOUT: this host fell
                # silent for the watchdog's time and the firmware released by itself.
                stuck = _stalled_opening(latest, low) if new & Fault.STALL else None
                cause = "" if not new & Fault.STALL else \
                    f": {'an actuator' if stuck is None else ACTUATORS[stuck]} could not open"
                v = Violation("device_fault", f"while opening, the glove reports {new.name}"
                              f"{cause}", actuator=stuck, faults=int(new))
                self._emit(RunnerEvent(trial, t, "safety_stop", f"{v.kind}: {v.detail}", v))
                return v
            if all(x <= lo + m for x, lo, m in zip(latest.position, low, _OPEN_MARGIN,
                                                  strict=True)):
                return None
            time.sleep(min(self.cfg.period_s, 0.05))
        return None

    def _scene_snapshot(self) -> object | None:
        """The device's scene for the browsers' 3-D view, None where it has none or it
        failed (a view only: no reason to stop the glove)."""
        if not isinstance(self.device, SnapshotsScene):
            return None
        try:
            return self.device.scene_snapshot()
        except Exception:  # noqa: BLE001 - logged (once a trial); the grasp goes on
            if not self._snapshot_failed:
                log.warning("grasp runner: scene snapshot failed", exc_info=True)
            self._snapshot_failed = True
            return None

    def _run_trial(self, req: TrialRequest) -> TrialResult:
        """One trial; in real time with the garbage collector held off until the glove
        has opened (`glove.realtime.collector_paused`)."""
        if not self.cfg.realtime:
            return self._trial(req)
        with collector_paused():
            return self._trial(req)

    def _trial(self, req: TrialRequest) -> TrialResult:
        trial, task = req.trial, req.task
        period = self.cfg.period_s
        peak = over = 0.0
        t = 0.0
        self._snapshot_failed = False
        self._emit(RunnerEvent(trial, 0.0, "trial_started", f"{task.grasp} / {task.object_name}"))
        try:
            obs = self.device.reset(task)
            if isinstance(self.controller, AcceptsForceLimits):
                # The controller shapes its output to the patient's limits.
                self.controller.set_force_limits(self.limits.force_max)
            self.controller.reset(task)
        except Exception as exc:  # noqa: BLE001 - whatever fails, the glove is stopped
            kind = "device" if isinstance(exc, DeviceError) else "software"
            self._safe_stop(trial, 0.0, "fault", f"reset failed: {exc}",
                            Violation(kind, f"reset failed: {exc}"))
            return TrialResult(trial, task, "failed", None, 0.0, None, 0.0, str(exc))
        status, reason = "completed", ""
        stop: Violation | None = None
        start = time.monotonic()
        next_tick = start
        steps = max(1, int(round(req.duration_s / period)))
        for k in range(steps):
            if self._stop_trial.is_set():
                status, reason = "stopped", "operator stop"
                self._safe_stop(trial, t, "operator_stop", "stop requested")
                break
            violation = check_observation(obs, self.limits)
            cmd: Command | None = None
            if violation is None:
                try:
                    cmd = self.controller(obs)
                except Exception as exc:  # noqa: BLE001 - a failing policy is a safety event
                    violation = Violation("bad_command", f"controller failed: {exc}")
                if cmd is not None and violation is None:
                    violation = check_command(cmd, self.limits)
            if violation is not None:
                status, reason = "safety_stopped", f"{violation.kind}: {violation.detail}"
                stop = violation
                self._safe_stop(trial, t, "safety_stop", reason, violation)
                break
            assert cmd is not None
            try:
                obs = self.device.step(cmd)
            except Exception as exc:  # noqa: BLE001 - a command that fails stops the glove
                kind = ("plant_fault" if isinstance(exc, PlantFaultError) else
                        "device" if isinstance(exc, DeviceError) else "software")
                status, reason = "safety_stopped", f"{kind}: {exc}"
                stop = Violation(kind, str(exc))
                self._safe_stop(trial, t, "fault", reason, stop)
                break
            t = (k + 1) * period   # a product, not a running sum: no drift over a trial
            peak = max(peak, max(obs.force[:ROTARY]))
            over = max(over, finger_over_limit(obs.force, self.limits))
            scene = self._scene_snapshot()
            self._emit(RunnerSample(trial, t, obs, cmd, scene))
            self.counters.periods += 1
            if self.cfg.realtime:
                next_tick += period
                lateness = time.monotonic() - next_tick
                if lateness > 0:
                    if lateness > 0.5 * period:
                        self.counters.deadline_misses += 1
                    self.counters.max_lateness_s = max(self.counters.max_lateness_s, lateness)
                    next_tick = time.monotonic()
                else:
                    # Sleep in slices so a stop request is seen promptly.
                    while not self._stop_trial.is_set():
                        left = next_tick - time.monotonic()
                        if left <= 0:
                            break
                        time.sleep(min(left, 0.005))
        else:
            self._safe_stop(trial, t, "trial_ended", "time limit reached: releasing")
        void = stop is not None and stop.void
        # After a blow-up the world is frozen and the firmware reads the pinned senses as
        # SENSOR_RANGE: the blow-up's doing, no glove's, so the release is not watched.
        opening = None if void else self._watch_release(trial, t, obs.faults)
        if opening is not None and status != "failed":
            status, reason, stop = "safety_stopped", f"{opening.kind}: {opening.detail}", opening
        success: bool | None = None
        slip: float | None = None
        if isinstance(self.device, ReportsGraspOutcome):
            try:
                res = self.device.grasp_outcome()
            except Exception:  # noqa: BLE001 - the glove has stopped; the judgement is lost
                log.exception("grasp runner: trial %s: the device's judgement failed", trial)
                res = None
            if res is not None:
                success, slip = res
        if status != "completed":
            success = None if void or success is None else False
        self._emit(RunnerEvent(trial, t, "trial_ended", status))
        return TrialResult(trial, task, status, success, peak, slip,
                           time.monotonic() - start, reason, stop, over)


class HoldController:
    """Holds every actuator at a constant mode and setpoint (bring-up and tests)."""

    name = "hold"
    version = "1"

    def __init__(self, command: Command | None = None) -> None:
        self.command = command or Command.all(Mode.OFF)

    def reset(self, task: GraspTask) -> None:
        del task

    def __call__(self, obs: Observation) -> Command:
        del obs
        return self.command


@dataclass
class Collector:
    """A listener that keeps everything it hears (tests, short runs)."""

    items: list[object] = field(default_factory=list)

    def __call__(self, item: object) -> None:
        self.items.append(item)

    def of(self, kind: type) -> list:
        return [i for i in self.items if isinstance(i, kind)]
