"""A calibration sweep or a hand identification whose glove is disarmed under it (its firmware
restarts, or a STOP comes from elsewhere) ends at once as FAILED, saying so: it must not go on
pressing a glove that refuses every COMMAND and report what it read as a result (before, a
sweep whose firmware restarted in its last level went to review with pairs read at 0 A).

Real parts: the emulator (the firmware core behind a pseudo-terminal), the SerialDevice, the
emulated rig; the hand identification runs on the physics emulator."""

from __future__ import annotations

import tempfile
import threading
import time
from pathlib import Path

import pytest

from firmware.emulator_process import EmulatorConfig, EmulatorProcess
from glove import protocol as p
from glove.calibration_hand import CallbackHandRig, HandPlan, HandProcedure
from glove.calibration_procedure import CalibrationProcedure, Phase, SweepPlan
from glove.calibration_rig import EmulatorRig
from glove.calibration_steps import unattended_answer
from glove.device import Command, Fault
from glove.serial_config import SerialConfig
from glove.serial_device import SerialDevice
from sim.hand_profile import write_hand_profile
from sim.model import PatientProfile
from tests.browser_util import assert_plain_words

QUICK = SweepPlan(angles_deg=(0.0, 30.0), levels=3, fit_levels=(0, 2), fit_samples=3,
                  validate_samples=2)
PAIRS = 2 * (2 * QUICK.fit_samples + QUICK.validate_samples)   # 16


@pytest.fixture
def emulator():
    with EmulatorProcess(EmulatorConfig(seed=1)) as emu:
        yield emu


@pytest.fixture
def device(emulator):
    # The build box is shared: tolerate a scheduling hiccup longer than the default 0.5 s.
    dev = SerialDevice(SerialConfig(emulator.port, kind="emulator", silence_timeout_s=2.0))
    yield dev
    dev.close()


@pytest.mark.parametrize("disarm", ["firmware restart", "stop from elsewhere"])
def test_a_sweep_whose_glove_is_disarmed_in_its_last_level_fails_saying_so(
        emulator, device, monkeypatch, disarm):
    proc = CalibrationProcedure.current_force(device, EmulatorRig(device), "middle",
                                              plan=QUICK)
    step, disarmed_at = device.step, []

    def step_disarmed_once(cmd: Command):
        if len(proc.points) == PAIRS - 2 and not disarmed_at:   # the last level, sampling
            disarmed_at.append(len(proc.points))
            if disarm == "firmware restart":
                emulator.reset_firmware()   # boots disarmed, every actuator OFF
            else:
                device.send_message(p.Stop())
        return step(cmd)

    monkeypatch.setattr(device, "step", step_disarmed_once)
    while proc.state.phase is not Phase.REVIEW and not proc.state.finished:
        s = proc.state
        proc.advance(unattended_answer(s.expects))
    s = proc.state
    assert disarmed_at, "the sweep never reached its last level"
    assert s.phase is Phase.FAILED, (s.phase, [q.current_a for q in proc.points])
    want, words = ((Fault.RESET, "the glove restarted") if disarm == "firmware restart"
                   else (Fault.NOT_ARMED, "the glove was disarmed (a Stop from elsewhere)"))
    assert s.faults & want and words in s.message, (s.faults, s.message)
    assert_plain_words(s.message)
    assert len(proc.points) == disarmed_at[0]   # nothing read from the disarmed glove
    with pytest.raises(ValueError, match="no result"):
        proc.result()


def test_a_hand_identification_whose_glove_is_disarmed_fails_saying_so():
    """A STOP from elsewhere mid-probe: before, the probe went on closing a disarmed glove for
    2.8 s and failed blaming a jam ("did not close to its reach ... a jam, or something in
    its way"); late in the last sweep it went on to review."""
    with tempfile.TemporaryDirectory() as tmp:
        hand = write_hand_profile(Path(tmp) / "stiff.toml",
                                  PatientProfile(0.5, 1.0 / 3, 0.5 / 3, 0.002))
        with EmulatorProcess(EmulatorConfig(object="glue_jar", hand=hand)) as emu, \
                SerialDevice(SerialConfig(emu.port, kind="emulator")) as dev:
            proc = HandProcedure(dev, CallbackHandRig(emu.clear), HandPlan(digits=("index",)))

            def run() -> None:
                while not proc.state.finished and proc.state.phase is not Phase.REVIEW:
                    s = proc.state
                    proc.advance(unattended_answer(s.expects))

            th = threading.Thread(target=run, daemon=True)
            th.start()
            deadline = time.monotonic() + 60.0
            while len(proc.record.time_s) < 20 and th.is_alive():
                assert time.monotonic() < deadline, "the probe did not start"
                time.sleep(0.01)
            dev.send_message(p.Stop())
            at = len(proc.record.time_s)
            th.join(timeout=30.0)
            s = proc.state
            assert s.phase is Phase.FAILED, (s.phase, s.message)
            assert s.faults & Fault.NOT_ARMED, s
            assert "the glove was disarmed (a Stop from elsewhere)" in s.message, s
            assert_plain_words(s.message)
            assert proc.result().status == "failed"
            assert len(proc.record.time_s) <= at + 3, (at, len(proc.record.time_s))
