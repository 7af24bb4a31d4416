"""Runs a guided calibration procedure for the app, off the app's loop thread.

The procedure's `advance()` drives the glove (seconds of current sweeps), so a worker thread
runs it; the app loop only enqueues answers and renders the snapshots the worker posts back.
While a procedure runs, the glove is the calibration's: no grasp can start.
"""

from __future__ import annotations

import logging
import queue
import threading
from collections.abc import Callable
from dataclasses import dataclass

log = logging.getLogger(__name__)

PROCEDURE_LABELS: dict[str, str] = {
    "Actuator force (current → force)": "current-force",
    "Thumb CMC torque (current → torque)": "current-torque",
    "Fingertip sensor (FSR)": "fsr",
}
TARGETS: dict[str, tuple[str, ...]] = {
    "current-force": ("thumb", "index", "middle", "ring", "little"),
    "current-torque": ("thumb_cmc",),
    "fsr": ("thumb", "index"),
}


@dataclass(frozen=True)
class CalibrationUpdate:
    """Posted to the app loop after every step: the procedure's state (and result)."""

    state: object
    result: object | None
    error: str = ""


class CalibrationSession:
    def __init__(self, procedure: str, target: str, device, emulated: bool,
                 post: Callable[[CalibrationUpdate], None]) -> None:
        from glove.calibration_procedure import CalibrationProcedure
        from glove.calibration_rig import EmulatorRig, HardwareRig

        if procedure not in TARGETS or target not in TARGETS[procedure]:
            raise ValueError(f"no {procedure!r} calibration for {target!r}")
        rig = EmulatorRig(device) if emulated else HardwareRig(device)
        if procedure == "current-force":
            self.proc = CalibrationProcedure.current_force(device, rig, target)
        elif procedure == "current-torque":
            self.proc = CalibrationProcedure.current_torque(device, rig)
        else:
            self.proc = CalibrationProcedure.fsr(device, rig, target)
        self._post = post
        self._answers: queue.Queue[object] = queue.Queue()
        self._thread = threading.Thread(target=self._work, name="calibration", daemon=True)
        self._thread.start()
        self._publish()

    @property
    def finished(self) -> bool:
        return self.proc.state.finished

    def answer(self, value: float | None) -> None:
        self._answers.put(value)

    def cancel(self) -> None:
        self.proc.cancel()           # thread-safe: opens the glove at the safe speed
        self._answers.put(_STOP)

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
        while True:
            value = self._answers.get()
            if value is _STOP or self.proc.state.finished:
                self._publish()
                return
            try:
                self.proc.advance(value)       # type: ignore[arg-type]
                self._publish()
            except ValueError as exc:         # a value the step does not accept
                self._publish(str(exc))
            except Exception as exc:  # noqa: BLE001 - device trouble ends the procedure
                log.exception("calibration step failed")
                self.proc.cancel()
                self._publish(f"The calibration stopped: {exc}")
                return
            if self.proc.state.finished:
                return


_STOP = object()
