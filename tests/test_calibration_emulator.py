"""Calibration procedures on the emulator, end to end: the fits recover the plant's hidden truth,
reach its noise floor, are stored as versions and applied, and the firmware then uses them."""

from __future__ import annotations

import threading
import time
from collections.abc import Callable

import numpy as np
import pytest

from firmware.emulator_process import EmulatorConfig, EmulatorProcess
from glove import protocol as p
from glove.calibration import adc_full_scale, fsr_conductance, mape_pct, weights_to_force_n
from glove.calibration_procedure import (
    ROTARY_PLAN,
    CalibrationProcedure,
    InputKind,
    Phase,
    ProcedureState,
    SweepPlan,
    apply_calibrations,
    describe_active,
)
from glove.calibration_results import ForcePoint
from glove.calibration_rig import EMULATOR_CMC_LEVER_M, EmulatorRig, HardwareRig, fsr_target
from glove.calibration_steps import unattended_answer
from glove.calibration_sweeps import settling_drift_pct
from glove.device import N_ACTUATORS, ActuatorSetpoint, Command, Fault, GraspTask, Mode
from glove.kinematics import force_ratio
from glove.serial_device import SerialConfig, SerialDevice
from sessions.store import SessionStore

INDEX, CMC = 1, 5
SEED = 1  # index: true gain 8 % above the firmware's nominal, so uncalibrated force is off


@pytest.fixture
def emulator():
    emu = EmulatorProcess(EmulatorConfig(seed=SEED, reveal_truth=True))
    emu.start()
    yield emu
    emu.stop()


@pytest.fixture
def device(emulator):
    # The build box is shared: tolerate a scheduling hiccup longer than the default 0.5 s.
    dev = SerialDevice(SerialConfig(emulator.port, kind="emulator", silence_timeout_s=2.0))
    yield dev
    dev.close()


@pytest.fixture
def store(tmp_path):
    with SessionStore(tmp_path / "sessions.db") as s:
        yield s


def advance_to_review(proc: CalibrationProcedure) -> ProcedureState:
    """Answer every prompt as the emulated technician (the suggested values) until the fit is
    up for review or the procedure ended."""
    while proc.state.phase is not Phase.REVIEW and not proc.state.finished:
        s = proc.state
        proc.advance(unattended_answer(s.expects))
    return proc.state


def run_to_review(proc: CalibrationProcedure) -> None:
    s = advance_to_review(proc)
    assert s.phase is Phase.REVIEW, s.message


def review_retrying_a_watchdog_release(make: Callable[[], CalibrationProcedure],
                                       emulator: EmulatorProcess) -> CalibrationProcedure:
    """run_to_review on a procedure from `make`, once more if (and only if) the firmware's
    300 ms watchdog released the glove: the procedure feeds it every telemetry period, but a
    stall of this shared VM past the watchdog's margin trips it, as it should."""
    n = len(emulator.events)
    proc = make()
    s = advance_to_review(proc)
    fired = [e for e in emulator.events[n:] if e.get("event") == "watchdog"]
    if s.phase is Phase.FAILED and s.faults & Fault.HEARTBEAT_TIMEOUT and fired:
        e = fired[-1]
        print(f"\nthe watchdog released the glove at step {s.step_index} of {s.n_steps}, "
              f"{(e['t_us'] - e['detail_us']) / 1e3:.0f} ms after the last command or "
              f"heartbeat (emulator loop gap {(e['t_us'] - e['prev_poll_us']) / 1e3:.1f} ms):"
              f" {s.message} Running the procedure once more.")
        proc = make()
        s = advance_to_review(proc)
    assert s.phase is Phase.REVIEW, s.message
    return proc


def true_force(truth: dict, axis: int, current_a: np.ndarray) -> np.ndarray:
    k, q = truth["force_per_amp"][axis], truth["force_quadratic_per_a"][axis]
    i = np.asarray(current_a, float)
    return k * (i + q * i * i)


def one(axis: int, mode: Mode, value: float = 0.0) -> Command:
    sp = [ActuatorSetpoint(Mode.OFF)] * N_ACTUATORS
    sp[axis] = ActuatorSetpoint(mode, value)
    return Command(tuple(sp))


def delivered_force_n(device: SerialDevice, params, setpoint_n: float
                      ) -> tuple[float, float]:
    """Press the index on the load cell (angle 0) at a force setpoint. Returns the actuator
    force the load cell shows through Eq. 18, and the force the glove reports."""
    device.sim_set(p.SimKind.LOAD_CELL_ANGLE_RAD, INDEX, 0.0)
    device.reset(GraspTask("cylinder", "calibration"))
    cmd = one(INDEX, Mode.FORCE, setpoint_n)
    for _ in range(80):  # close onto the load cell and settle (the 2 Hz loop: about 3 s)
        device.step(cmd)
    forces, reported = [], []
    for _ in range(10):
        reported.append(device.step(cmd).force[INDEX])
        pos, _, lc = device.calibration_data(p.CalKind.LOAD_CELL_SAMPLE, INDEX)
        ratio = float(force_ratio(params.digit("index"), params.joint_limits, pos * 1e3)[0])
        forces.append(lc / ratio)
    device.stop()
    return float(np.mean(forces)), float(np.mean(reported))


@pytest.mark.slow
def test_current_force_recovers_truth_stores_applies_and_firmware_uses_it(
        emulator, device, store, params):
    truth = emulator.truth()
    before, reported = delivered_force_n(device, params, 5.0)
    # Uncalibrated, the glove reports its setpoint, but the nominal table is off for this plant.
    assert abs(reported - 5.0) / 5.0 < 0.03
    assert abs(before - 5.0) / 5.0 > 0.06

    proc = review_retrying_a_watchdog_release(
        lambda: CalibrationProcedure.current_force(device, EmulatorRig(device), "index"),
        emulator)
    res = proc.result()
    cal = res.calibration
    assert res.quality.n_fit + len(res.quality.outliers) == 135
    assert res.quality.n_validate == 90
    # Recovery: within 5 % of the hidden truth over the calibrated current range.
    i = np.linspace(*cal.current_range_a, 60)
    rel = np.abs(cal(i) - true_force(truth, INDEX, i)) / true_force(truth, INDEX, i)
    assert rel.max() < 0.05, rel.max()
    # Noise floor: the true curve's MAPE on the same held-out readings.
    val = [q for q in proc.points if q.subset == "validate"]
    cur = np.array([q.current_a for q in val])
    scale = force_ratio(params.digit("index"), params.joint_limits,
                        np.array([q.position * 1e3 for q in val])) * np.cos(
        [q.angle_rad for q in val])
    lc = np.array([q.load_cell_n for q in val])
    floor = mape_pct(true_force(truth, INDEX, cur) * scale, lc)
    assert res.quality.mape_pct <= 1.2 * floor, (res.quality.mape_pct, floor)
    assert res.noise_floor_pct is not None and res.noise_floor_pct <= 2 * floor
    assert len(res.plot.points) == 225 and res.plot.curve_x[0] == 0.0
    assert res.warnings == ()
    # The table runs to 1.25 x the highest current swept: what lies past the largest
    # measured force is the fitted curve, and the summary says where that begins.
    top = res.measured_max
    assert res.table_max == pytest.approx(res.table_y[-1]) and res.table_y[-1] > 1.05 * top
    assert f"Measured up to {top:.2f} N; the glove's readings above that, up to " \
           f"{res.table_max:.2f} N, follow the fitted curve" in res.summary()

    proc.advance()  # accept
    assert proc.state.phase is Phase.DONE
    rec = proc.save(store, device.info.identity, "tester", device.info.firmware_version)
    assert rec.kind == "current_force" and rec.version == 1 and rec.active
    # Its worst error is stored in actuator force, what the glove reads and limits, not at
    # the load cell, which sees about a tenth of it through the linkage (Eq. 18).
    worst = max(abs(q.measured - q.fitted) for q in res.plot.points if q.subset == "validate")
    assert rec.max_error == pytest.approx(worst) == res.details["max_error_n"]
    assert rec.max_error > 3 * res.quality.max_error
    assert rec.coefficients["actuators"]["index"]["n_validate"] == 90
    proc.apply()
    table = device.calibration_data(p.CalKind.TABLE_READ, INDEX)
    assert table[len(table) // 2:] == pytest.approx(res.table_y, rel=1e-6)

    # The firmware now closes its force loop and converts observations through the new table:
    # the setpoint lands on the real force, and the reported force is the real force.
    after, reported = delivered_force_n(device, params, 5.0)
    assert abs(after - 5.0) / 5.0 < 0.03, after
    assert abs(reported - after) / after < 0.03, (reported, after)


@pytest.mark.slow
def test_current_torque_recovers_truth_at_noise_floor(emulator, device, store):
    truth = emulator.truth()
    assert truth["cmc_lever_m"] == pytest.approx(EMULATOR_CMC_LEVER_M)
    proc = review_retrying_a_watchdog_release(
        lambda: CalibrationProcedure.current_torque(device, EmulatorRig(device)), emulator)
    res = proc.result()
    cal = res.calibration
    assert res.quality.n_fit + len(res.quality.outliers) == ROTARY_PLAN.n_fit
    assert res.quality.n_validate == 48
    i = np.linspace(*cal.current_range_a, 60)
    rel = np.abs(cal(i) - true_force(truth, CMC, i)) / true_force(truth, CMC, i)
    assert rel.max() < 0.05, rel.max()
    val = [q for q in proc.points if q.subset == "validate"]
    cur = np.array([q.current_a for q in val])
    lc = np.array([q.load_cell_n for q in val])
    pred = true_force(truth, CMC, cur) / (truth["cmc_lever_m"] * np.cos([q.angle_rad
                                                                         for q in val]))
    floor = mape_pct(pred, lc)
    assert res.quality.mape_pct <= 1.2 * floor, (res.quality.mape_pct, floor)
    # Each level is read once the thumb has stopped creeping back from the step's overshoot:
    # after 1 s of settling its load cell still fell by 0.8-1.7 % over a hold's readings on
    # each of 20 plants (seeds 5000-5019, bench.bench_calibration --plan-baseline); after
    # 2.5 s it moved by 0.37 % at most.
    drift = settling_drift_pct([q for q in proc.points if isinstance(q, ForcePoint)])
    assert abs(drift) < 0.5, drift
    proc.advance()
    rec = proc.save(store, device.info.identity, "tester")
    assert rec.kind == "current_torque" and rec.error_unit == "N·m"
    assert rec.max_error == pytest.approx(res.details["max_error_nm"]) and rec.max_error < 0.01
    assert rec.coefficients["actuators"]["thumb_cmc"]["lever_m"] == pytest.approx(
        EMULATOR_CMC_LEVER_M)
    proc.apply()
    table = device.calibration_data(p.CalKind.TABLE_READ, CMC)
    assert table[len(table) // 2:] == pytest.approx(res.table_y, rel=1e-6)


def _true_fsr_force(truth: dict, g_us: np.ndarray) -> np.ndarray:
    a, b = truth["fsr_us_per_n"], truth["fsr_curvature_per_n"]
    return (np.sqrt(1.0 + 4.0 * b * g_us / a) - 1.0) / (2.0 * b)


def _fsr_adc_of_force(truth: dict, circuit, force_n: np.ndarray) -> np.ndarray:
    g = truth["fsr_us_per_n"] * force_n * (1 + truth["fsr_curvature_per_n"] * force_n) * 1e-6
    v = circuit.fsr_supply_v * g * circuit.fsr_pulldown_ohm / (1 + g * circuit.fsr_pulldown_ohm)
    return v / circuit.adc_ref_v * adc_full_scale(circuit)


def test_fsr_recovers_truth_within_0_1_n_and_firmware_uses_it(emulator, device, store,
                                                             params):
    truth = emulator.truth()
    c = params.sensors
    proc = CalibrationProcedure.fsr(device, EmulatorRig(device), "index")
    assert proc.state.expects.kind is InputKind.CONFIRM
    run_to_review(proc)
    res = proc.result()
    cal = res.calibration
    assert (res.quality.n_fit + len(res.quality.outliers), res.quality.n_validate) == (120, 80)
    probe = np.linspace(weights_to_force_n(25.0), weights_to_force_n(200.0), 40)
    got = cal.force_n(_fsr_adc_of_force(truth, c, probe))
    assert np.max(np.abs(got - probe)) < 0.1
    val = [q for q in proc.points if q.subset == "validate"]
    g_us = fsr_conductance(np.array([q.raw for q in val], float), c) * 1e6
    floor = mape_pct(_true_fsr_force(truth, g_us), weights_to_force_n([q.mass_g for q in val]))
    assert res.quality.mape_pct <= 1.2 * floor, (res.quality.mape_pct, floor)
    # The paper's weights reach 1.96 N; the table goes on to the FSR's range on the fitted
    # curve, and the technician reads so before accepting (and the record keeps both).
    assert res.measured_max == pytest.approx(weights_to_force_n(200.0))
    assert res.table_max == pytest.approx(c.fsr_force_max_n) and res.extrapolated
    assert (f"Measured up to 1.96 N; the glove's readings above that, up to "
            f"{c.fsr_force_max_n:.2f} N, follow the fitted curve, unmeasured") in res.summary()
    assert res.coefficients()["measured_max"] == pytest.approx(res.measured_max)

    def fingertip_error_n(mass_g: float) -> float:
        device.sim_set(p.SimKind.FSR_WEIGHT_G, fsr_target(INDEX), mass_g)
        time.sleep(0.1)
        readings = []
        for _ in range(10):
            device.step(Command.all(Mode.OFF))
            readings.append(device.observation().fingertip_force_n[INDEX])
        device.sim_set(p.SimKind.FSR_WEIGHT_G, fsr_target(INDEX), 0.0)
        return abs(float(np.mean(readings)) - float(weights_to_force_n(mass_g)))

    # 100 g: where the firmware's uncalibrated line (80 uS per N) is furthest from the
    # plant's curved truth (about 0.055 N off; at 200 g the two cross and differ by 0.025 N,
    # twice the calibrated error only by a hair).
    before = fingertip_error_n(100.0)
    proc.advance()
    proc.save(store, device.info.identity, "tester")
    proc.apply()
    after = fingertip_error_n(100.0)
    assert after < 0.03 and after < before / 2, (before, after)


def test_saved_versions_carry_other_sensors_and_reapply_after_restart(
        emulator, device, store):
    identity = device.info.identity
    for sensor in ("thumb", "index"):
        proc = CalibrationProcedure.fsr(device, EmulatorRig(device), sensor)
        run_to_review(proc)
        proc.advance()
        proc.save(store, identity, "tester")
    active = store.active_calibrations(identity)
    assert active["fsr"].version == 2
    assert set(active["fsr"].coefficients["sensors"]) == {"thumb", "index"}
    assert [h.version for h in store.calibration_history(identity, "fsr")] == [1, 2]
    # A freshly booted firmware has its default tables: a session re-sends the active ones.
    applied = apply_calibrations(device, active)
    assert applied == ["fsr:index v2", "fsr:thumb v2"]
    want = active["fsr"].coefficients["sensors"]["thumb"]
    assert device.calibration_data(p.CalKind.TABLE_READ, 6)[:len(want["table_x"])] == \
        pytest.approx(want["table_x"], rel=1e-6)
    ages = describe_active(active)
    assert {(a.kind, a.target) for a in ages} == {("fsr", "thumb"), ("fsr", "index")}
    assert all(0 <= a.age_s < 600 for a in ages)


def test_inputs_are_checked_and_cancel_opens_the_glove(device):
    proc = CalibrationProcedure.current_force(device, EmulatorRig(device), "index")
    with pytest.raises(ValueError, match="no input|confirmation"):
        proc.advance(3.0)
    proc.advance()
    s = proc.state
    assert s.expects.kind is InputKind.NUMBER and s.expects.unit == "deg"
    for bad in (95.0, float("nan"), "ten", True):
        with pytest.raises(ValueError):
            proc.advance(bad)
        assert proc.state == s  # refused answers change nothing
    proc.advance(0.0)
    assert proc.state.phase is Phase.MEASURING and proc.state.expects.kind is InputKind.NONE
    worker = threading.Thread(target=proc.advance)
    worker.start()
    time.sleep(1.0)  # mid-approach
    proc.cancel()
    worker.join(timeout=10)
    assert proc.state.phase is Phase.CANCELLED and proc.state.finished
    with pytest.raises(ValueError, match="no result"):
        proc.result()
    with pytest.raises(ValueError):
        proc.advance()
    assert device.telemetry.mode[INDEX] in (Mode.RELEASE, Mode.OFF)


QUICK = SweepPlan(angles_deg=(0.0, 30.0), levels=3, fit_levels=(0, 2), fit_samples=3,
                  validate_samples=2)


def test_repeated_angle_fails_with_a_clear_message(device):
    proc = CalibrationProcedure.current_force(device, EmulatorRig(device), "middle",
                                              plan=QUICK)
    proc.advance()
    proc.advance(10.0)
    while proc.state.expects.kind is InputKind.NONE:
        proc.advance()
    proc.advance(11.0)  # the second angle repeats the first
    assert proc.state.phase is Phase.FAILED
    assert "repeats an earlier angle" in proc.state.message
    with pytest.raises(ValueError, match="no result"):
        proc.result()


def test_a_stall_past_the_watchdog_ends_the_procedure_as_a_watchdog_release(
        emulator, device, monkeypatch):
    """The host stops commanding for 1 s mid-press (longer than the keep-alive's hold and the
    300 ms watchdog): the firmware releases, and the procedure says so."""
    step, calls = device.step, []

    def stalling_step(cmd: Command):
        calls.append(cmd)
        if len(calls) == 15:  # approaching the load cell
            time.sleep(1.0)
        return step(cmd)

    monkeypatch.setattr(device, "step", stalling_step)
    n = len(emulator.events)
    proc = CalibrationProcedure.current_force(device, EmulatorRig(device), "middle", plan=QUICK)
    s = advance_to_review(proc)
    assert s.phase is Phase.FAILED and s.faults & Fault.HEARTBEAT_TIMEOUT, s
    assert "watchdog released it" in s.message
    emulator.wait_for("watchdog", timeout_s=1.0, after=n)


@pytest.mark.slow
def test_hardware_rig_takes_typed_load_cell_readings(device):
    """On a bench without a streamed load cell the technician types each reading while the
    glove keeps pressing (here the emulator's load cell stands in for the technician)."""
    rig = HardwareRig(device)
    proc = CalibrationProcedure.current_force(device, rig, "middle", plan=QUICK)
    typed = 0
    while not proc.state.finished and proc.state.phase is not Phase.REVIEW:
        s = proc.state
        if s.expects.kind is InputKind.NUMBER and s.expects.unit == "N":
            time.sleep(0.4)  # a technician reading the display; the glove must hold on
            assert device.telemetry.mode[2] == Mode.FORCE
            proc.advance(device.calibration_data(p.CalKind.LOAD_CELL_SAMPLE, 2)[2])
            typed += 1
        elif s.expects.kind is InputKind.NUMBER:  # the technician mounts at this angle
            device.sim_set(p.SimKind.LOAD_CELL_ANGLE_RAD, 2, np.radians(s.expects.suggested))
            proc.advance(s.expects.suggested)
        else:
            proc.advance()
    assert proc.state.phase is Phase.REVIEW, proc.state.message
    assert typed == QUICK.n_fit + QUICK.n_validate
    assert proc.result().quality.mape_pct < 10.0
