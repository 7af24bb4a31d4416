"""The app's calibration session on the emulated glove: steps that expect no input (the
current sweeps) run on their own, answers to steps that have passed are dropped, and cancel
stops a sweep mid-way and opens the glove."""

from __future__ import annotations

import queue
import time

import pytest

from app.calibration_session import CalibrationSession, CalibrationUpdate
from firmware.emulator_process import EmulatorConfig, EmulatorProcess
from glove.calibration_procedure import InputKind, Phase
from glove.calibration_steps import unattended_answer
from glove.device import Mode
from glove.serial_device import SerialConfig, SerialDevice
from tests.browser_util import wait_until

pytestmark = pytest.mark.slow

INDEX = 1


@pytest.fixture
def device(firmware_built):
    emu = EmulatorProcess(EmulatorConfig(seed=1))
    emu.start()
    dev = SerialDevice(SerialConfig(emu.port, kind="emulator", silence_timeout_s=2.0))
    yield dev
    dev.close()
    emu.stop()


def answer_setup(session: CalibrationSession) -> None:
    """Answer as the app's panel does (suggested values) until the first sweep step."""
    while (s := session.proc.state).expects.kind is not InputKind.NONE:
        assert not s.finished, s.message
        session.answer(unattended_answer(s.expects))
        wait_until(lambda s=s: session.proc.state is not s, what=f"step {s.title!r} answered")


def test_sweep_runs_on_its_own_and_cancel_opens_the_glove(device):
    updates: queue.Queue[CalibrationUpdate] = queue.Queue()
    session = CalibrationSession("current-force", "index", device, True, updates.put)
    try:
        answer_setup(session)
        first = session.proc.state
        assert first.phase is Phase.MEASURING, first.title
        # Nobody answers the sweep steps: the worker presses through them itself.
        wait_until(lambda: session.proc.state.step_index >= first.step_index + 3
                   or session.proc.state.finished, timeout_s=45,
                   what=f"sweep past {first.title!r} without an answer")
        s = session.proc.state
        assert s.phase is Phase.MEASURING and s.expects.kind is InputKind.NONE, s.message
        assert s.n_fit + s.n_validate > 0
        assert device.telemetry.mode[INDEX] == Mode.FORCE   # pressing on the load cell
        t0 = time.monotonic()
        session.cancel()
        wait_until(lambda: session.finished, timeout_s=5, what="cancel mid-sweep")
        assert time.monotonic() - t0 < 2.0
        assert session.proc.state.phase is Phase.CANCELLED
        assert device.telemetry.mode[INDEX] in (Mode.RELEASE, Mode.OFF)
        session._thread.join(timeout=5)
        assert not session._thread.is_alive()
        posted = []
        while not updates.empty():
            posted.append(updates.get())
        assert not [u.error for u in posted if u.error], "an answer reached a step it was not for"
        assert posted[-1].state.phase is Phase.CANCELLED
    finally:
        session.close()


def test_an_answer_to_a_step_that_has_passed_is_dropped(device):
    session = CalibrationSession("fsr", "index", device, True, lambda _u: None)
    try:
        first = session.proc.state
        assert first.expects.kind is InputKind.CONFIRM
        session.answer(None)
        session.answer(None)   # a double click: it answered the set-up step, not the next
        wait_until(lambda: session.proc.state is not first, what="set-up confirmed")
        placed = session.proc.state
        assert placed.title.startswith("25 g, placement 1"), placed.title
        time.sleep(1.0)
        assert session.proc.state is placed, session.proc.state.title
    finally:
        session.close()
