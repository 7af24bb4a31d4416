"""The physics emulator (`sim.emulator`): the firmware behind a real pseudo-terminal with the
simulated hand and a Table 3 object as its plant. A grasp run over the wire lifts the object
and is judged by physics as the simulation judges it on the same seed; a blown-up plant faults
the firmware, which releases, and the emulator goes on serving; the calibration bench is
the same glove off the hand; bad objects and grasps are refused on the command line."""

from __future__ import annotations

import subprocess
import sys
from collections.abc import Iterator

import pytest

from app.cli import main
from firmware.emulator_device import BENCH_OBJECT, EmulatorDevice
from firmware.emulator_process import EmulatorConfig, EmulatorProcess
from glove import protocol as p
from glove.calibration_steps import unattended_answer
from glove.device import (
    N_ACTUATORS,
    STOP_FAULTS,
    ActuatorSetpoint,
    Command,
    DeviceError,
    Fault,
    GraspTask,
    Mode,
    PlantFaultError,
)
from glove.kinematics import force_ratio
from glove.params import GloveParams
from glove.serial_config import SerialConfig
from policy.evaluate import episode_seed, evaluate, run_device_episode, runner_controller
from policy.scripted import ScriptedController
from sim.env import GraspEnv, GraspEnvCfg
from tests.browser_util import wait_until

INDEX = 1


@pytest.fixture(scope="module")
def emulator() -> Iterator[EmulatorProcess]:
    emu = EmulatorProcess(EmulatorConfig(object="glue_jar"))
    emu.start()
    yield emu
    emu.stop()


@pytest.fixture
def device(emulator: EmulatorProcess) -> Iterator[EmulatorDevice]:
    dev = EmulatorDevice(SerialConfig(emulator.port), plant=emulator)
    yield dev
    dev.close()


def _close_index(newtons: float) -> Command:
    sp = [ActuatorSetpoint(Mode.OFF)] * N_ACTUATORS
    sp[INDEX] = ActuatorSetpoint(Mode.FORCE, newtons)
    return Command(tuple(sp))


def test_a_scripted_glue_jar_grasp_over_the_wire_is_judged_as_the_simulation_judges_it(
        emulator: EmulatorProcess, device: EmulatorDevice) -> None:
    seed = episode_seed(0, "glue_jar", 0)
    sim = evaluate(ScriptedController(), episodes=1, seed=0, objects=["glue_jar"]).objects[0]
    emu = run_device_episode(device, runner_controller(ScriptedController(), "scripted"),
                             GraspTask("cylinder", "glue_jar", seed=seed),
                             duration_s=GraspEnvCfg().episode_s)
    out = emulator.latest("outcome")
    assert out is not None and out["seed"] == seed and out["state"] == "ended"
    assert out["lifted"] and out["raised_m"] >= 0.02, out    # the physics raised the jar
    # The wire delays a command by up to one firmware tick: the grasp moves a little, never
    # across the success rule's margins (2 cm raise, 1 cm slip).
    assert sim.success_rate == 1.0 and emu["success"] == 1.0
    assert abs(emu["slip"] - sim.mean_slip_m) < 0.001
    assert emu["peak"] == pytest.approx(sim.mean_peak_force_n, rel=0.05)
    assert emu["return"] == pytest.approx(sim.mean_return, rel=0.05)


def test_the_flat_box_lateral_grasp_holds_on_both_paths(
        emulator: EmulatorProcess, device: EmulatorDevice) -> None:
    """The lateral grasp's position-held digits meet the flat box before their pose: POSITION's
    current limit rests them on it (they once pressed at 13 N and faulted STALL), and the grasp
    holds over the wire as in the simulation, with no stop-fault."""
    seed = episode_seed(0, "flat_box", 0)
    sim = evaluate(ScriptedController(), episodes=1, seed=0, objects=["flat_box"]).objects[0]
    emu = run_device_episode(device, runner_controller(ScriptedController(), "scripted"),
                             GraspTask("lateral", "flat_box", seed=seed),
                             duration_s=GraspEnvCfg().episode_s)
    assert sim.success_rate == 1.0 and emu["success"] == 1.0
    assert not device.observation().faults & STOP_FAULTS


def test_a_failed_current_sense_ends_the_simulated_episode_as_a_failure() -> None:
    """A current sense that fails (pinned at full scale) during the lift: the firmware in the
    loop faults SENSOR_RANGE and the environment's episode ends on it as a failure, as the
    runner safe-stops the glove on it."""
    env = GraspEnv(objects=("glue_jar",))
    obs, _ = env.reset(seed=episode_seed(0, "glue_jar", 0), options={"object": "glue_jar"})
    ctrl = ScriptedController()
    for step in range(env.max_steps):
        if step == 20:
            assert env.scene is not None and env.scene.rig is not None
            env.scene.rig.sim_set(int(p.SimKind["SENSOR_PIN"]), INDEX, 1.0)
        obs, _, terminated, truncated, info = env.step(ctrl(obs))
        if terminated or truncated:
            break
    env.close()
    assert terminated and info["faults"] & Fault.SENSOR_RANGE and not info["is_success"]


def test_a_plant_blow_up_faults_the_firmware_which_releases_and_the_emulator_serves_on(
        emulator: EmulatorProcess, device: EmulatorDevice) -> None:
    device.reset(GraspTask("cylinder", "glue_jar", seed=3))
    for _ in range(10):
        obs = device.step(_close_index(5.0))
    assert obs.faults == Fault.NONE and obs.position[INDEX] > 0.002
    n = len(emulator.events)
    emulator.poison()
    fault = emulator.wait_for("plant_fault", after=n)
    assert fault["placement"] == emulator.latest("scene")["placement"]   # type: ignore[index]
    # The step says the simulation failed, not a sensor of the glove.
    with pytest.raises(PlantFaultError, match="the emulator's physics blew up"):
        device.step(_close_index(5.0))
    wait_until(lambda: bool(device.observation().faults & Fault.SENSOR_RANGE), timeout_s=5.0,
               what="the firmware's SENSOR_RANGE")
    assert all(m in (Mode.RELEASE, Mode.OFF) for m in device.telemetry.mode)  # opening
    assert emulator.events_named("sensor_range", after=n)
    assert len(emulator.events_named("plant_fault", after=n)) == 1      # reported once
    judged = emulator.wait_for("outcome", after=n)     # the grasp is void, as in the env
    assert judged["plant_fault"] and not judged["success"], judged
    assert device.ping() < 1.0                                          # still answers
    # The next task thaws the world and the glove grasps again.
    obs = device.reset(GraspTask("cylinder", "glue_jar", seed=4))
    assert obs.faults == Fault.NONE, repr(obs.faults)
    for _ in range(10):
        obs = device.step(_close_index(5.0))
    assert obs.faults == Fault.NONE and obs.position[INDEX] > 0.002
    device.stop()


def test_mounting_the_load_cell_puts_the_glove_on_the_bench_until_the_next_task(
        emulator: EmulatorProcess, device: EmulatorDevice, params: GloveParams) -> None:
    device.reset(GraspTask("cylinder", "glue_jar", seed=5))
    with pytest.raises(DeviceError, match="UNSUPPORTED"):   # the hand has no load cell
        device.calibration_data(p.CalKind.LOAD_CELL_SAMPLE, INDEX)
    device.sim_set(p.SimKind.LOAD_CELL_ANGLE_RAD, INDEX, 0.0)
    device.reset(GraspTask("cylinder", BENCH_OBJECT))        # a sweep arms on the bench
    for _ in range(30):
        device.step(_close_index(6.0))
    pos, current_a, load_cell_n = device.calibration_data(p.CalKind.LOAD_CELL_SAMPLE, INDEX)
    assert pos > 0.005 and current_a > 0.05               # the finger pressing the cell
    # Eq. 18 at 0°: the cell reads the actuator's force through the linkage ratio R(p); the
    # force is the uncalibrated firmware's (its nominal gain differs from this glove's).
    ratio = float(force_ratio(params.digit("index"), params.joint_limits, pos * 1e3)[0])
    assert load_cell_n / ratio == pytest.approx(6.0, rel=0.3)
    assert emulator.latest("scene")["plant"] == "bench"                 # type: ignore[index]
    device.stop()
    device.reset(GraspTask("cylinder", "glue_jar", seed=5))
    assert emulator.latest("scene")["plant"] == "hand"                  # type: ignore[index]
    with pytest.raises(DeviceError, match="UNSUPPORTED"):
        device.calibration_data(p.CalKind.LOAD_CELL_SAMPLE, INDEX)


@pytest.mark.parametrize("args,named", [
    (["--object", "teapot"], ["teapot", "glue_jar", "heavy_box"]),
    (["--object", "pen", "--grasp", "cylinder"], ["cylinder", "pen", "tripod"]),
    (["--grasp", "tripod"], ["--grasp", "--object"]),
])
def test_the_command_refuses_an_unknown_object_or_a_grasp_that_does_not_fit(
        args: list[str], named: list[str], capsys: pytest.CaptureFixture[str]) -> None:
    try:
        code = main(["emulator", *args, "--duration-s", "1"])
    except SystemExit as exc:
        code = int(exc.code or 0)
    err = capsys.readouterr().err
    assert code == 2 and "Traceback" not in err
    line = next(ln for ln in err.splitlines() if "error:" in ln)
    assert all(word in line for word in named), line


def test_the_module_refuses_a_grasp_that_does_not_fit_naming_the_allowed_one() -> None:
    proc = subprocess.run([sys.executable, "-m", "sim.emulator", "--object", "pen", "--grasp",
                           "cylinder"], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "tripod" in proc.stderr, proc.stderr


def test_a_blow_up_in_a_trial_on_the_emulated_glove_stops_it_as_void(
        emulator: EmulatorProcess, device: EmulatorDevice, params: GloveParams) -> None:
    """Through the runner, as the app runs a glove trial: the firmware's SENSOR_RANGE on the
    pinned senses, seen while the glove opens, is the blow-up's doing and no second stop."""
    from policy.runner import GraspRunner, RunnerSample, TrialRequest, TrialResult
    from policy.safety import SafetyLimits

    results: list[TrialResult] = []
    samples: list[RunnerSample] = []

    def listen(item: object) -> None:
        if isinstance(item, RunnerSample):
            samples.append(item)
            if len(samples) == 10:
                emulator.poison()
        elif isinstance(item, TrialResult):
            results.append(item)
    runner = GraspRunner(device, runner_controller(ScriptedController(), "scripted"),
                         SafetyLimits.for_device(params), listeners=[listen])
    try:
        runner.request_trial(TrialRequest(GraspTask("cylinder", "glue_jar", seed=5), 4.0))
        wait_until(lambda: bool(results), timeout_s=30.0, what="the trial's result")
    finally:
        runner.close()
    result = results[0]
    assert result.stop is not None and result.stop.kind == "plant_fault", result.stop
    assert result.success is None          # void: no judgement of the grasp
    assert result.stop_reason.startswith("plant_fault: the emulator's physics blew up")

    # The voided grasp's fault line is no fault of what runs next on the same glove: a hand
    # identification (bench reset, then the emulator's empty hand) runs to its end.
    from glove.calibration_hand import CallbackHandRig, HandPlan, HandProcedure

    proc = HandProcedure(device, CallbackHandRig(emulator.clear), HandPlan(digits=("index",)))
    while not proc.state.finished:
        proc.advance(unattended_answer(proc.state.expects))
    assert proc.result().status == "identified", proc.result().reason
