"""Runs a guided calibration procedure for the app, off the app's loop thread.

The procedure's `advance()` drives the glove (seconds of current sweeps), so a worker thread
runs it; the app loop only enqueues answers and renders the snapshots the worker posts back.
Steps that expect no input are the device work itself: the worker advances them at once (the
glove is armed and pressing between them), so only input steps wait for the operator.
While a procedure runs, the glove is the calibration's: no grasp can start.

The patient's hand identification (`glove.calibration_hand.HandProcedure`, issue 19) runs the
same way: a step machine of the same shape, within the patient's force limits, its set-up on
the emulator the emulator's own (the object taken out of the simulated hand).
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass

from glove.calibration_hand import HAND_PROCEDURE, HandProcedure
from glove.calibration_procedure import PROCEDURE_TARGETS, CalibrationProcedure, InputKind
from glove.realtime import collector_paused

log = logging.getLogger(__name__)

PROCEDURE_LABELS: dict[str, str] = {
    "Actuator force (current → force)": "current-force",
    "Thumb CMC torque (current → torque)": "current-torque",
    "Fingertip sensor (FSR)": "fsr",
    "Patient's hand stiffness (relaxed hand)": HAND_PROCEDURE,
}
HAND_TARGET = "all fingers and thumb"
TARGETS: dict[str, tuple[str, ...]] = {**PROCEDURE_TARGETS, HAND_PROCEDURE: (HAND_TARGET,)}


@dataclass(frozen=True)
class CalibrationUpdate:
    """Posted to the app loop after every step: the procedure's state (and result)."""

    state: object
    result: object | None
    error: str = ""


@dataclass(frozen=True)
class HandSetup:
    """What the hand identification needs besides the glove: the patient's force limits
    (ACTUATORS order) and, on the emulator, how to empty its simulated hand."""

    patient_force_max: tuple[float, ...]
    clear: Callable[[], object] | None = None


class CalibrationSession:
    def __init__(self, procedure: str, target: str, device, emulated: bool,
                 post: Callable[[CalibrationUpdate], None], params=None,
                 hand: HandSetup | None = None) -> None:
        from glove.calibration_rig import EmulatorRig, HardwareRig

        if procedure not in TARGETS or target not in TARGETS[procedure]:
            raise ValueError(f"no {procedure!r} calibration for {target!r}")
        self.procedure = procedure
        self.proc: CalibrationProcedure | HandProcedure
        if procedure == HAND_PROCEDURE:
            from glove.calibration_hand import NOMINAL_TABLE_SCALE_SD, CallbackHandRig

            if hand is None:
                raise ValueError("the hand identification needs the patient's limits")
            self.proc = HandProcedure(
                device, CallbackHandRig(hand.clear if emulated else None), params=params,
                patient_force_max=hand.patient_force_max,
                force_table="the glove's active current-force table",
                force_scale_rel_sd=NOMINAL_TABLE_SCALE_SD)
        else:
            rig = EmulatorRig(device) if emulated else HardwareRig(device)
            self.proc = CalibrationProcedure.create(procedure, target, device, rig,
                                                    params=params)
        self._post = post
        self._answers: queue.Queue[tuple[object, object]] = queue.Queue()
        self._thread = threading.Thread(target=self._work, name="calibration", daemon=True)
        self._thread.start()
        self._publish()

    @property
    def finished(self) -> bool:
        return self.proc.state.finished

    def answer(self, value: float | None) -> None:
        """Answer the step shown now; an answer to a step that has passed is dropped."""
        self._answers.put((self.proc.state, value))

    def cancel(self) -> None:
        self.proc.cancel()           # thread-safe: opens the glove at the safe speed
        self._answers.put((None, _STOP))

    def close(self) -> None:
        self.cancel()
        self._thread.join(timeout=10.0)

    def _publish(self, error: str = "") -> None:
        state = self.proc.state
        result = None
        try:
            result = self.proc.result()
        except ValueError:
            pass
        self._post(CalibrationUpdate(state, result, error))

    def _work(self) -> None:
        """Advance step by step: input steps on the operator's answer, the others at once."""
        while not (state := self.proc.state).finished:
            value = None
            if state.expects.kind is not InputKind.NONE:
                asked, value = self._answers.get()
                if value is _STOP:
                    self._publish()
                    return
                if asked is not self.proc.state:
                    continue         # a double click, or a click on a step that has passed
            if not self._advance(value):
                return

    def _advance(self, value: object) -> bool:
        """Run one step and post the new state. False when the procedure had to stop."""
        try:
            # A step moves the glove (it may be armed already): no collection pauses it.
            with collector_paused(collect=False):
                self.proc.advance(value)   # type: ignore[arg-type]
            self._publish()
        except ValueError as exc:         # a value the step does not accept (or cancelled)
            self._publish("" if self.proc.state.finished else str(exc))
        except Exception as exc:  # noqa: BLE001 - device trouble ends the procedure
            log.exception("calibration step failed")
            self.proc.cancel()
            self._publish(f"The calibration stopped: {exc}")
            return False
        return True


_STOP = object()
