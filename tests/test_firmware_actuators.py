"""The firmware in the loop (`sim.firmware_rig`): the simulation's actuators are the firmware's
control core driving the glove's actuator model, with the MuJoCo hand and object as the load."""

from __future__ import annotations

import math

import numpy as np
import pytest
from scipy import signal

from glove.device import ActuatorSetpoint, Command, Fault, GraspTask, Mode, PlantFaultError
from glove.grasps import grasp_type
from glove.params import default_params
from sim.device import SimDevice
from sim.firmware_rig import RigState
from sim.model import SimCfg
from sim.objects import object_spec
from sim.scene import GraspScene

pytestmark = pytest.mark.numerics   # also run on another FP path: tests/fp_paths.py

P = default_params()


def _scene(name: str = "glue_jar", **cfg: object) -> GraspScene:
    sc = GraspScene(P, object_spec(name), cfg=SimCfg(**cfg))  # type: ignore[arg-type]
    sc.reset(grasp_type(object_spec(name).grasp), noise_seed=3)
    return sc


def _force(values: list[float]) -> Command:
    return Command(tuple(ActuatorSetpoint(Mode.FORCE, v) for v in values))


def test_measured_force_is_the_firmware_estimate_from_filtered_current() -> None:
    """A 13 N step on every digit: the measured force lags the plan and differs from it exactly
    as the winding current through the firmware's 5th-order 2 Hz Butterworth and its nominal
    current-to-force line does (scipy's filter of the same design, not the firmware's code)."""
    sc = _scene()
    fmax = np.array([13.0] * 5 + [0.35])
    sens = P.sensors
    ticks = sens.current_loop_hz
    steps = int(round(1.0 / ticks / sc.model.opt.timestep))
    wind, duty, meas = [], [], []
    for k in range(150):        # 1.5 s of control ticks, the command resent at 10 Hz
        if k % 10 == 0:
            sc.command([Mode.FORCE] * 6, fmax)
        sc.rig.step(steps)  # type: ignore[union-attr]
        st = sc.rig.state()  # type: ignore[union-attr]
        wind.append(st.winding_a[:5])
        duty.append(st.duty[:5])
        meas.append(st.force[:5])
    wind_a, meas_n = np.array(wind), np.array(meas)
    # The sense circuit reads the current's magnitude; the firmware signs it by the duty it
    # drove during that tick (the one decided at the tick before).
    sign = np.sign(np.vstack([np.ones((1, 5)), np.array(duty)[:-1]]))
    sign[sign == 0] = 1.0
    sos = signal.butter(sens.current_filter_order, sens.current_filter_cutoff_hz, fs=ticks,
                        output="sos")
    # The nominal line is 25 N at the 0.75 A stall current (firmware/core/board.hpp), before
    # any calibration.
    model_n = signal.sosfilt(sos, np.abs(wind_a) * sign, axis=0) * (25.0 / 0.75)
    assert np.sqrt(np.mean((meas_n - model_n) ** 2)) < 0.15
    # The plan is 13 N from the first tick; the estimate gets there only after the filter's lag.
    assert np.all(meas_n[9] < 0.5 * 13.0)
    # While a digit closes freely the back-EMF holds its current down: the estimate is far
    # from the plan for much of the closing, as the glove's would be.
    assert np.mean(np.abs(meas_n - 13.0)) > 1.0


def test_the_actuator_model_is_the_joints_inertia_and_damping() -> None:
    sc = _scene()
    inertia, emf = sc.rig.axis_constants()  # type: ignore[union-attr]
    dof = sc._vadr
    assert np.allclose(sc.model.dof_armature[dof], inertia)
    assert np.all(sc.model.dof_damping[dof] == 0.0)
    # The back-EMF stands where the paper's simulation put 1300 N/(m/s) of actuator damping.
    assert np.all((emf[:5] > 0.7 * 1300) & (emf[:5] < 1.3 * 1300))


def test_ideal_actuators_report_what_they_apply() -> None:
    sc = _scene(actuators="ideal")
    assert sc.rig is None
    sc.command([Mode.FORCE] * 6, [13.0] * 5 + [0.35])
    sc.step()
    assert sc.forces()[:5] == pytest.approx([13.0] * 5)


def _index_in_a_stiff_hand(drive: str, rest_deg: tuple[float, float, float] = (0, 0, 0)
                           ) -> GraspScene:
    """The glue jar's scene with the index finger's springs 20 times the default (MCP about
    0.6 N·m/rad, Modified Ashworth 2-3), at rest at `rest_deg` (MCP, PIP, DIP)."""
    sc = _scene(drive=drive)
    m = sc.model
    for joint, deg in zip(("mcp", "pip", "dip"), rest_deg, strict=True):
        j = m.joint(f"index_{joint}").id
        m.jnt_stiffness[j] *= 20
        m.qpos_spring[m.jnt_qposadr[j]] = math.radians(deg)
    return sc


def _press_index(sc: GraspScene, force_n: float, seconds: float
                 ) -> list[tuple[RigState, float]]:
    """The index in FORCE at `force_n` (the other digits OFF), the command resent at 10 Hz;
    after each control tick, the firmware's state and the nut's true speed (m/s)."""
    steps = int(round(0.01 / sc.model.opt.timestep))
    modes = [Mode.OFF, Mode.FORCE] + [Mode.OFF] * 4
    out = []
    for k in range(int(round(seconds * 100))):
        if k % 10 == 0:
            sc.command(modes, [0.0, force_n] + [0.0] * 4)
        sc.rig.step(steps)  # type: ignore[union-attr]
        out.append((sc.rig.state(), float(sc.data.qvel[sc._vadr[1]])))  # type: ignore[union-attr]
    return out


def test_a_self_locking_drive_holds_a_load_its_motor_cannot_and_its_current_does_not_see_it(
) -> None:
    """A finger pressed at 6 N, whose spring then doubles (as a load coming on): the
    back-drivable model yields to a new balance at the setpoint; the self-locking one (the real
    gear) holds the stroke, and the load it carries is beyond what the current tells."""
    for drive in ("back-drivable", "self-locking"):
        sc = _index_in_a_stiff_hand(drive)
        before = _press_index(sc, 6.0, 2.0)[-1][0]
        m = sc.model
        for joint in ("mcp", "pip", "dip"):
            m.jnt_stiffness[m.joint(f"index_{joint}").id] *= 2
        after = _press_index(sc, 6.0, 2.0)[-1][0]
        assert not (before.faults or after.faults), drive
        moved_mm = (before.position[1] - after.position[1]) * 1e3
        assert after.force[1] == pytest.approx(6.0, rel=0.1), drive   # the firmware's estimate
        if drive == "back-drivable":
            assert moved_mm > 0.5 and after.motor_force[1] < 1.3 * 6.0
        else:
            assert abs(moved_mm) < 0.1 and after.motor_force[1] > 1.8 * 6.0


def test_a_flexed_hands_springs_do_not_drive_a_self_locking_glove() -> None:
    """Springs at rest flexed (MCP 51°, PIP and DIP 30°) pull a stiff finger closed as the glove
    presses at 2 N. Back-drivable, they drive the motor, whose current trips OVER_FORCE; a
    self-locking drive closes no faster than its motor turns free at its duty, with no fault,
    its current showing nothing of the pull."""
    noload_m_s = P.actuators.linear_speed_max_mm_s * 1e-3
    for drive in ("back-drivable", "self-locking"):
        run = _press_index(_index_in_a_stiff_hand(drive, (51, 30, 30)), 2.0, 1.0)
        faults = Fault(np.bitwise_or.reduce([st.faults for st, _ in run]))
        if drive == "back-drivable":
            assert faults & Fault.OVER_FORCE
            continue
        assert not faults
        # After the first command's tick (the boot's hold gives a little under the pull).
        excess_m_s = max(v - st.duty[1] * noload_m_s for st, v in run[10:])
        assert excess_m_s < 0.5e-3
        last = run[-1][0]
        assert last.position[1] > 0.002                       # it closed
        assert abs(last.force[1]) < 0.5 and last.motor_force[1] < -10.0   # the screw holds back


def test_a_drive_the_model_does_not_know_is_refused() -> None:
    with pytest.raises(ValueError, match="drive must be one of"):
        SimCfg(drive="worm").validate()


def test_a_setpoint_outside_the_range_is_clamped_by_the_firmware() -> None:
    dev = SimDevice()
    dev.reset(GraspTask("cylinder", "glue_jar", seed=0))
    obs = dev.step(_force([20.0] * 5 + [0.1]))
    assert obs.faults & Fault.BAD_COMMAND
    obs = dev.step(_force([5.0] * 5 + [0.1]))
    assert not obs.faults & Fault.BAD_COMMAND


def test_physics_that_blows_up_faults_the_firmware_and_it_releases() -> None:
    """NaN in MuJoCo: the world stands still, every current sense reads full scale, the
    firmware latches SENSOR_RANGE and releases; the simulated glove's step says the episode
    is void (`PlantFaultError`) and nothing hangs."""
    dev = SimDevice()
    dev.reset(GraspTask("cylinder", "glue_jar", seed=0))
    for _ in range(5):
        dev.step(_force([13.0] * 5 + [0.2]))
    assert dev.scene is not None and dev.scene.rig is not None
    dev.scene.rig.poison()
    with pytest.raises(PlantFaultError, match="the simulation's physics blew up"):
        dev.step(_force([13.0] * 5 + [0.2]))
    assert not dev.scene.plant_ok
    st = dev.scene.firmware_state()
    assert st.frozen and st.faults & Fault.SENSOR_RANGE
    assert np.all(np.isfinite(st.position)) and np.all(np.isfinite(st.force))
    assert st.plant_faults == 1
    assert set(st.mode.tolist()) <= {int(Mode.RELEASE), int(Mode.OFF)}


def test_a_recorded_simulation_trial_measures_what_the_firmware_estimates(tmp_path) -> None:
    """A simulation trial recorded as the app records it: its stored measured force lags the
    planned 13 N and matches the model of the firmware's estimate (the winding current of the
    same trial, replayed on the same seed, through scipy's 5th-order 2 Hz Butterworth and the
    nominal current-to-force line), not the plan."""
    from policy.runner import (
        Collector,
        GraspRunner,
        HoldController,
        RunnerCfg,
        RunnerSample,
        TrialRequest,
    )
    from policy.safety import SafetyLimits
    from sessions.recorder import Recorder
    from sessions.review import trial_samples
    from sessions.store import SessionStore

    task = GraspTask("cylinder", "glue_jar", seed=5)
    hold = _force([13.0] * 5 + [0.2])
    dev = SimDevice()
    with SessionStore(tmp_path / "s.db") as store:
        store.create_patient("P-0001", "right")
        store.register_glove("sim", "n/a")
        session = store.start_session("P-0001", "sim", operator="t", device_kind="sim")
        with Recorder(store) as rec:
            trial = rec.start_trial(session.id, "cylinder", "glue_jar", policy_name="hold",
                                    policy_version="1")
            col = Collector()
            runner = GraspRunner(dev, HoldController(hold), SafetyLimits.for_device(P),
                                 RunnerCfg(realtime=False), [col])
            runner.add_listener(lambda item: rec.record(trial.id, item.observation, item.command)
                                if isinstance(item, RunnerSample) else None)
            runner.request_trial(TrialRequest(task, 3.0, trial=trial.id))
            assert runner.wait_idle(60.0)
            runner.close()
            rec.end_trial(trial.id, status="completed").result(10)
        stored = trial_samples(store, trial.id)
    assert len(stored) >= 20
    planned, measured = stored.planned[:, :5], stored.measured[:, :5]
    assert np.all(planned == pytest.approx(13.0))
    assert np.all(measured[:3] < 0.5 * 13.0)             # it lags the plan
    # The same trial again, on the same seed and commands, watched at every control tick.
    replay = SimDevice()
    replay.reset(task)
    sc = replay.scene
    assert sc is not None and sc.rig is not None
    tick_steps = int(round(1.0 / P.sensors.current_loop_hz / sc.model.opt.timestep))
    per_period = sc.frame_skip // tick_steps
    wind, duty, at_boundary = [], [], []
    modes = [sp.mode for sp in hold.setpoints]
    values = [sp.value for sp in hold.setpoints]
    for _ in range(len(stored)):
        sc.command(modes, values)
        for _k in range(per_period):
            sc.advance(tick_steps)
            st = sc.firmware_state()
            wind.append(st.winding_a[:5])
            duty.append(st.duty[:5])
        at_boundary.append(sc.firmware_state().force[:5])
    assert np.array(at_boundary) == pytest.approx(measured, abs=1e-5)  # the replay is exact
    sign = np.sign(np.vstack([np.ones((1, 5)), np.array(duty)[:-1]]))
    sign[sign == 0] = 1.0
    sos = signal.butter(P.sensors.current_filter_order, P.sensors.current_filter_cutoff_hz,
                        fs=P.sensors.current_loop_hz, output="sos")
    model = signal.sosfilt(sos, np.abs(np.array(wind)) * sign, axis=0) * (25.0 / 0.75)
    model_at_samples = model[per_period - 1::per_period]
    assert np.sqrt(np.mean((measured - model_at_samples) ** 2)) < 0.15
    assert np.mean(np.abs(measured - planned)) > 1.0    # and it is not the plan
