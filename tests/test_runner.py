"""GraspRunner: stops on command, on a NaN or out-of-range action, and on a device fault."""

from __future__ import annotations

import gc
import os
import time
from pathlib import Path

import numpy as np
import pytest

from firmware.emulator_process import EmulatorConfig, EmulatorProcess
from glove.device import (
    N_ACTUATORS,
    ROTARY,
    ActuatorSetpoint,
    Command,
    GraspTask,
    Mode,
    Observation,
)
from glove.params import default_params
from glove.serial_device import SerialConfig, SerialDevice
from policy.learned import LearnedController
from policy.runner import (
    Collector,
    GraspRunner,
    HoldController,
    RunnerCfg,
    RunnerEvent,
    RunnerSample,
    TrialRequest,
    TrialResult,
    _stalled_opening,
)
from policy.safety import SafetyLimits, finger_over_limit
from sessions.review import VOID_STOP_PREFIX
from sim.device import SimDevice
from sim.model import SimCfg

TASK = GraspTask("cylinder", "glue_jar", seed=3)


def _force_all(value: float) -> Command:
    sps = [ActuatorSetpoint(Mode.FORCE, value)] * (N_ACTUATORS - 1)
    return Command((*sps, ActuatorSetpoint(Mode.FORCE, 0.1)))


@pytest.fixture(scope="module")
def sim():
    dev = SimDevice()
    yield dev
    dev.close()


def _run(device, controller, params, request, realtime=False, stop_after_samples=None):
    col = Collector()
    runner = GraspRunner(device, controller, SafetyLimits.for_device(params),
                         RunnerCfg(realtime=realtime), [col])
    if stop_after_samples is not None:
        def stopper(item, n=stop_after_samples):
            if isinstance(item, RunnerSample) and len(col.of(RunnerSample)) == n:
                runner.request_stop()
        runner.add_listener(stopper)
    runner.request_trial(request)
    assert runner.wait_idle(60.0)
    runner.close()
    return col


def test_stop_takes_effect_within_one_control_period(sim, params):
    col = _run(sim, HoldController(_force_all(4.0)), params, TrialRequest(TASK, 3.0, trial=1),
               realtime=True, stop_after_samples=5)
    samples = col.of(RunnerSample)
    # The stop arrived after the 5th sample; no further policy command was sent.
    assert len(samples) <= 6
    result = col.of(TrialResult)[-1]
    assert result.status == "stopped"
    kinds = [e.kind for e in col.of(RunnerEvent)]
    assert "operator_stop" in kinds


def test_no_garbage_collection_pauses_a_realtime_grasp(sim, params):
    """A full collection holds every thread, the keep-alive too: none runs from before the
    glove is armed until it has opened; the collector is back once the trial has ended."""
    enabled: list[bool] = []
    col = Collector()
    runner = GraspRunner(sim, HoldController(_force_all(4.0)), SafetyLimits.for_device(params),
                         RunnerCfg(), [col, lambda item: enabled.append(gc.isenabled())
                                         if isinstance(item, RunnerSample) else None])
    assert gc.isenabled()
    runner.request_trial(TrialRequest(TASK, 1.0, trial=1))
    assert runner.wait_idle(60.0)
    runner.close()
    assert col.of(TrialResult)[-1].status == "completed"
    assert enabled and not any(enabled)
    assert gc.isenabled()


class _StopLog(SimDevice):
    """The simulated glove, noting when its stop arrives."""

    def __init__(self, log: list[str]) -> None:
        super().__init__()
        self.log = log

    def stop(self):
        self.log.append("glove stopped")
        return super().stop()


def test_the_glove_stops_before_anyone_hears_of_it(params):
    # A listener (the app's log, its store, every browser) can be slow on a loaded machine;
    # the stop must not wait for it, or the glove's watchdog sees a silent host meanwhile.
    log: list[str] = []
    dev = _StopLog(log)
    try:
        def listener(item):
            if isinstance(item, RunnerEvent) and item.kind == "operator_stop":
                log.append("listener told")
        col = Collector()
        runner = GraspRunner(dev, HoldController(_force_all(4.0)),
                             SafetyLimits.for_device(params), RunnerCfg(), [col, listener])
        def stopper(item):
            if isinstance(item, RunnerSample) and len(col.of(RunnerSample)) == 3:
                log.clear()     # the reset's own stop is not the one watched
                runner.request_stop()
        runner.add_listener(stopper)
        runner.request_trial(TrialRequest(TASK, 3.0, trial=1))
        assert runner.wait_idle(60.0)
        runner.close()
    finally:
        dev.close()
    assert col.of(TrialResult)[-1].status == "stopped"
    assert log[:2] == ["glove stopped", "listener told"]


class _NanPolicy:
    name, version = "nan", "1"

    def __init__(self, after: int) -> None:
        self.after, self.n = after, 0

    def reset(self) -> None:
        self.n = 0

    def __call__(self, obs):
        self.n += 1
        a = np.zeros(N_ACTUATORS, dtype=np.float32)
        if self.n > self.after:
            a[1] = np.nan
        return a


def test_nan_action_safe_stops(sim, params):
    ctl = LearnedController(_NanPolicy(after=3), params)  # type: ignore[arg-type]
    col = _run(sim, ctl, params, TrialRequest(TASK, 2.0, trial=2))
    result = col.of(TrialResult)[-1]
    assert result.status == "safety_stopped" and "finite" in result.stop_reason
    assert len(col.of(RunnerSample)) == 3
    assert any(e.kind == "safety_stop" for e in col.of(RunnerEvent))


def test_out_of_range_force_safe_stops(sim, params):
    col = _run(sim, HoldController(_force_all(20.0)), params, TrialRequest(TASK, 2.0, trial=3))
    result = col.of(TrialResult)[-1]
    assert result.status == "safety_stopped" and "outside" in result.stop_reason
    assert col.of(RunnerSample) == []         # never sent to the device


def test_the_peak_is_measured_against_each_fingers_own_limit(sim, params):
    # The index limited lower than the rest: its reading, not the highest limit, sets how far
    # over a limit the trial went; every reading in the peak counts, the last one too.
    limits = SafetyLimits.for_device(params, (6.5, 3.0, 6.5, 6.5, 6.5, 0.2))
    col = Collector()
    runner = GraspRunner(sim, HoldController(_force_all(3.0)), limits,
                         RunnerCfg(realtime=False), [col])
    runner.request_trial(TrialRequest(TASK, 3.0, trial=5))
    assert runner.wait_idle(60.0)
    runner.close()
    result = col.of(TrialResult)[-1]
    samples = col.of(RunnerSample)
    assert result.status == "completed" and samples
    assert result.peak_over_limit == max(finger_over_limit(x.observation.force, limits)
                                         for x in samples)
    assert result.peak_over_limit > result.peak_force / 6.5 + 0.2


@pytest.mark.parametrize("actuators", ["firmware", "ideal"])
def test_a_simulation_that_blows_up_stops_as_void_not_as_a_glove_fault(params, actuators):
    # With firmware actuators the blown-up plant pins the current senses at full scale and
    # the firmware latches SENSOR_RANGE, which the result once said as a sensor fault of the
    # glove; it is the simulation's failure, and the trial says so.
    device = SimDevice(params, SimCfg(actuators=actuators))
    col = Collector()
    runner = GraspRunner(device, HoldController(_force_all(4.0)),
                         SafetyLimits.for_device(params), RunnerCfg(realtime=False), [col])

    def blow_up(item):
        if isinstance(item, RunnerSample) and len(col.of(RunnerSample)) == 10:
            sc = device.scene
            if sc.rig is not None:
                sc.rig.poison()
            else:
                sc.data.qvel[0] = np.nan
    runner.add_listener(blow_up)
    runner.request_trial(TrialRequest(TASK, 3.0, trial=6))
    assert runner.wait_idle(60.0)
    runner.close()
    result = col.of(TrialResult)[-1]
    assert result.status == "safety_stopped" and result.success is None   # void, not failed
    assert result.void and result.stop is not None and result.stop.kind == "plant_fault"
    assert result.stop_reason.startswith("plant_fault: the simulation's physics blew up")
    assert result.stop_reason.startswith(VOID_STOP_PREFIX)   # how the store tells it void
    assert len(col.of(RunnerSample)) == 10      # the blown-up step is no sample
    # The next trial on the same device starts from a sound world.
    runner = GraspRunner(device, HoldController(_force_all(4.0)),
                         SafetyLimits.for_device(params), RunnerCfg(realtime=False), [col])
    runner.request_trial(TrialRequest(TASK, 1.0, trial=7))
    assert runner.wait_idle(60.0)
    runner.close()
    assert col.of(TrialResult)[-1].status == "completed"
    device.close()


def test_patient_limit_lowers_device_limit(params):
    limits = SafetyLimits.for_device(params, (3.0, 3.0, 3.0, 3.0, 3.0, 0.1))
    assert limits.force_max[1] == 3.0
    with pytest.raises(ValueError, match="exceeds"):
        SafetyLimits.for_device(params, (30.0, 3.0, 3.0, 3.0, 3.0, 0.1))


def test_a_patients_range_of_motion_lowers_the_position_limit_and_is_enforced(sim, params):
    full = SafetyLimits.for_device(params)
    limits = SafetyLimits.for_device(params, None, (1.0, 0.5, 1.0, 1.0, 1.0, 1.0))
    lo, hi = full.position_min[1], full.position_max[1]
    assert limits.position_max[1] == pytest.approx(lo + 0.5 * (hi - lo))
    assert limits.position_max[2] == full.position_max[2]
    with pytest.raises(ValueError, match="range limit for index"):
        SafetyLimits.for_device(params, None, (1.0, 1.5, 1.0, 1.0, 1.0, 1.0))
    # A POSITION setpoint past the patient's range is refused before it reaches the glove.
    sps = [ActuatorSetpoint(Mode.OFF, 0.0)] * N_ACTUATORS
    sps[1] = ActuatorSetpoint(Mode.POSITION, lo + 0.8 * (hi - lo))
    col = Collector()
    runner = GraspRunner(sim, HoldController(Command(tuple(sps))), limits, RunnerCfg(), [col])
    runner.request_trial(TrialRequest(TASK, 1.0, trial=14))
    assert runner.wait_idle(60.0)
    runner.close()
    result = col.of(TrialResult)[-1]
    assert result.status == "safety_stopped" and "position" in result.stop_reason
    assert col.of(RunnerSample) == []


def test_device_fault_safe_stops(params):
    emu = EmulatorProcess(EmulatorConfig(seed=4, link=Path(f"/tmp/exoglove-runner-{os.getpid()}")))
    emu.start()
    dev = SerialDevice(SerialConfig(emu.port, kind="emulator"))
    try:
        col = Collector()
        runner = GraspRunner(dev, HoldController(_force_all(2.0)),
                             SafetyLimits.for_device(params), RunnerCfg(), [col])

        def unplug(item):
            if isinstance(item, RunnerSample) and len(col.of(RunnerSample)) == 4:
                emu.unplug()
        runner.add_listener(unplug)
        runner.request_trial(TrialRequest(TASK, 5.0, trial=4))
        assert runner.wait_idle(30.0)
        runner.close()
        result = col.of(TrialResult)[-1]
        assert result.status == "safety_stopped"
        assert "lost" in result.stop_reason
        assert any(e.kind == "fault" for e in col.of(RunnerEvent))
        # The emulated firmware released on its own watchdog (no valid command for 300 ms).
        assert emu.wait_for("watchdog", timeout_s=5.0)
    finally:
        dev.close()
        emu.stop()
        time.sleep(0.1)


def test_a_setpoint_the_wire_cannot_carry_is_refused_in_any_mode(sim, params):
    """An OFF or RELEASE setpoint carries no force, but the wire still has to encode it: one
    beyond float32 would raise in the serial encoder mid-trial, so it is refused first."""
    sps = [ActuatorSetpoint(Mode.OFF, 0.0)] * (N_ACTUATORS - 1)
    cmd = Command((*sps, ActuatorSetpoint(Mode.OFF, 1e39)))
    col = _run(sim, HoldController(cmd), params, TrialRequest(TASK, 1.0, trial=11))
    result = col.of(TrialResult)[-1]
    assert result.status == "safety_stopped"
    assert result.stop is not None and result.stop.kind == "bad_command"
    assert "float32" in result.stop_reason
    assert col.of(RunnerSample) == []


class _BrokenStep(SimDevice):
    """A simulated glove whose step raises an error no device should (a bug in a driver),
    once, on its `fail_at`-th call; it counts its stops."""

    def __init__(self, fail_at: int) -> None:
        super().__init__()
        self.fail_at, self.steps, self.stops = fail_at, 0, 0

    def step(self, command):
        self.steps += 1
        if self.steps == self.fail_at:
            raise RuntimeError("driver bug")
        return super().step(command)

    def stop(self):
        self.stops += 1
        return super().stop()


def test_an_uncaught_error_stops_the_glove_and_the_runner_serves_on(params):
    dev = _BrokenStep(fail_at=4)
    col = Collector()
    runner = GraspRunner(dev, HoldController(_force_all(4.0)), SafetyLimits.for_device(params),
                         RunnerCfg(realtime=False), [col])
    try:
        runner.request_trial(TrialRequest(TASK, 2.0, trial=12))
        assert runner.wait_idle(60.0)
        first = col.of(TrialResult)[-1]
        assert first.status == "safety_stopped" and first.stop is not None
        assert first.stop.kind == "software" and "driver bug" in first.stop_reason
        assert dev.stops == 1          # the safe stop
        assert any(e.kind == "fault" for e in col.of(RunnerEvent) if e.trial == 12)
        # The thread is alive: the next trial runs, and Stop still reaches it.
        runner.request_trial(TrialRequest(TASK, 30.0, trial=13))
        deadline = time.monotonic() + 30
        while not [s for s in col.of(RunnerSample) if s.trial == 13]:
            assert time.monotonic() < deadline, "the second trial never ran"
            time.sleep(0.01)
        runner.request_stop()
        assert runner.wait_idle(60.0)
        assert col.of(TrialResult)[-1].trial == 13
        assert col.of(TrialResult)[-1].status == "stopped"
    finally:
        runner.close()
        dev.close()


INDEX, MIDDLE = 1, 2


def _opening(position_mm: dict[int, float], speed_mm_s: dict[int, float]) -> Observation:
    """The glove mid-release: digits at `position_mm`, moving at `speed_mm_s` (others open,
    still); the thumb's rotation open."""
    pos = tuple(position_mm.get(i, 0.2) * 1e-3 for i in range(ROTARY)) + (0.0,)
    spd = tuple(speed_mm_s.get(i, 0.0) * 1e-3 for i in range(ROTARY)) + (0.0,)
    return Observation(1.0, pos, (0.0,) * N_ACTUATORS, spd, (0.0, 0.0))


@pytest.mark.parametrize(("position_mm", "speed_mm_s", "named"), [
    ({INDEX: 5.0, MIDDLE: 6.0}, {MIDDLE: -5.0}, INDEX),        # the middle still opening
    ({INDEX: 5.0, MIDDLE: 6.0}, {}, None),                     # both stalled: name neither
    ({INDEX: 0.4, MIDDLE: 6.0}, {MIDDLE: -5.0}, None),         # too near open to tell
    ({INDEX: 5.0}, {INDEX: 1.0}, INDEX),                       # easing back, towards closing
], ids=["one", "two", "near_open", "easing"])
def test_the_release_watch_names_the_one_digit_that_could_not_open(position_mm, speed_mm_s,
                                                                   named):
    limits = SafetyLimits.for_device(default_params())
    assert _stalled_opening(_opening(position_mm, speed_mm_s), limits.position_min) == named
