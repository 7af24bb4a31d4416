"""The step types of a guided calibration: what a step shows, what it expects, how it ends.

A procedure body is a generator of `Prompt`s (phase, title, instruction, expected input);
the step machine (`glove.calibration_procedure`) sends each answer back into it. The
procedure-to-target table `PROCEDURE_TARGETS` is the one list of what can be calibrated.
"""

from __future__ import annotations

import math
import threading
from collections.abc import Callable, Generator
from dataclasses import dataclass
from enum import Enum
from typing import TYPE_CHECKING, Any, Protocol

from glove.device import ACTUATORS, FINGERTIP_SENSORS, ROTARY, STOP_FAULTS, DeviceError, Fault
from glove.params import DIGITS

if TYPE_CHECKING:
    from glove.calibration_results import CalibrationResult
    from glove.calibration_rig import CalibrationDevice, CalibrationRig
    from glove.limits import DeviceLimits
    from glove.params import GloveParams

PROCEDURES = ("current-force", "current-torque", "fsr")
STORE_KIND = {"current-force": "current_force", "current-torque": "current_torque",
              "fsr": "fsr"}
PROCEDURE_TARGETS: dict[str, tuple[str, ...]] = {
    "current-force": DIGITS,                   # Eq. 18: each digit's linear actuator
    "current-torque": (ACTUATORS[ROTARY],),    # Eq. 19: the thumb CMC rotary actuator only
    "fsr": FINGERTIP_SENSORS,                  # Sec. 3.2: the thumb and index fingertip FSRs
}
"""What each procedure calibrates. "thumb" under current-torque would name the thumb's
linear actuator, which current-force calibrates; the CMC torque is "thumb_cmc"."""

BENCH_TASK_OBJECT = "calibration"
"""The object of the task a procedure arms the glove with: nothing is placed in the hand (the
physics emulator leaves its plant as the procedure's set-up left it: on the bench, or the
relaxed hand emptied)."""
FAULTS_THAT_END = STOP_FAULTS | Fault.NOT_ARMED
"""Faults that end a current sweep or a hand identification while it presses: those after
which a host must not go on commanding motion (`STOP_FAULTS`: over-force, over-position,
stall, sensor range, the watchdog, a lost link, a firmware restart), and NOT_ARMED. A glove
disarmed under a procedure (a STOP from elsewhere) or restarted (it boots disarmed, every
actuator OFF) refuses every COMMAND, so what the procedure reads since is no press: on the
emulator the unpowered lead screw kept the load cell's force, and a sweep whose firmware
restarted in its last level went on to review with pairs read at 0 A."""


def check_target(procedure: str, target: str) -> str:
    """`target` if `procedure` calibrates it; ValueError naming both otherwise."""
    if procedure not in PROCEDURE_TARGETS:
        raise ValueError(f"procedure must be one of {', '.join(PROCEDURES)}, got {procedure!r}")
    allowed = PROCEDURE_TARGETS[procedure]
    if target not in allowed:
        raise ValueError(f"target for {procedure} must be one of {', '.join(allowed)}, "
                         f"got {target!r}")
    return target


class InputKind(Enum):
    NONE = "none"          # advance() with no value: the procedure works (device I/O)
    NUMBER = "number"      # advance(value) with a number in `unit`, within [lo, hi]
    CONFIRM = "confirm"    # advance() (or True) once the technician has done the step


class Phase(Enum):
    SETUP = "setup"
    MEASURING = "measuring"
    REVIEW = "review"      # fit done: result() is there; confirm to accept
    DONE = "done"          # accepted: save() and apply()
    FAILED = "failed"      # message says why; nothing was stored or applied
    CANCELLED = "cancelled"


@dataclass(frozen=True)
class ExpectedInput:
    kind: InputKind
    unit: str = ""
    lo: float | None = None
    hi: float | None = None
    suggested: float | None = None   # a sensible value (the paper's, or the emulated rig's)


NONE = ExpectedInput(InputKind.NONE)
CONFIRM = ExpectedInput(InputKind.CONFIRM)


@dataclass(frozen=True)
class ProcedureState:
    """A snapshot for the UI."""

    procedure: str
    target: str
    step_index: int            # the shown step's number, from 1 (0 before the first)
    n_steps: int               # planned steps, for a progress bar
    phase: Phase
    title: str
    instruction: str           # plain words for the technician
    expects: ExpectedInput
    n_fit: int                 # pairs collected so far
    n_validate: int
    message: str = ""          # the last warning or the reason it failed
    faults: Fault = Fault.NONE  # the glove's faults that ended it (FAILED)

    @property
    def finished(self) -> bool:
        return self.phase in (Phase.DONE, Phase.FAILED, Phase.CANCELLED)


Prompt = tuple[Phase, str, str, ExpectedInput]
Body = Generator[Prompt, Any, "CalibrationResult"]


class StepCancelled(Exception):
    """The technician cancelled: the step machine opens the glove and stores nothing."""


class StepFailed(Exception):
    """A step cannot go on (message for the technician; the glove's faults if any)."""

    def __init__(self, message: str, faults: Fault = Fault.NONE) -> None:
        super().__init__(message)
        self.faults = faults


class _Stoppable(Protocol):
    def stop(self) -> Any: ...


class SteppedProcedure:
    """What the guided procedures' step machines share (`CalibrationProcedure`,
    `HandProcedure`): one thread advances, any thread may read `state` or call `cancel()`,
    and a cancel while no step runs ends the procedure at once. A subclass sets `_device`,
    `_state` and `_body` (its steps, a generator of prompts), and says how a step's outcome
    (`_run`) and a cancel between steps (`_end_cancelled`) change its state."""

    _device: _Stoppable
    _state: ProcedureState
    _body: Generator[Prompt, Any, Any]

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._cancel = threading.Event()

    @property
    def state(self) -> ProcedureState:
        return self._state

    def advance(self, value: float | bool | None = None) -> ProcedureState:
        """Answer the current step and run to the next one. Raises ValueError (state
        unchanged) for a value the step does not accept."""
        with self._lock:
            s = self._state
            if s.finished:
                raise ValueError(f"the procedure is {s.phase.value}: nothing to advance")
            answer = check_input(s.expects, value)
            self._run(lambda: self._body.send(answer))
            return self._state

    def cancel(self) -> None:
        """Stop now: the glove opens at the safe speed."""
        self._cancel.set()
        if self._lock.acquire(blocking=False):   # no step running: end it here
            try:
                if not self._state.finished:
                    self._body.close()
                    self._end_cancelled()
            finally:
                self._lock.release()

    def _run(self, step: Callable[[], Prompt]) -> None:
        raise NotImplementedError

    def _end_cancelled(self) -> None:
        raise NotImplementedError

    def _safe_stop(self) -> None:
        try:
            self._device.stop()
        except DeviceError:
            pass


class ProcedureContext(Protocol):
    """What a procedure body uses of the step machine running it."""

    @property
    def device(self) -> CalibrationDevice: ...

    @property
    def rig(self) -> CalibrationRig: ...

    @property
    def params(self) -> GloveParams: ...

    @property
    def limits(self) -> DeviceLimits: ...

    def check_cancel(self) -> None:
        """Raise StepCancelled once cancel() was called."""
        ...

    def sleep(self, seconds: float) -> None:
        """Wait, ending early (StepCancelled) on cancel."""
        ...

    def add_point(self, point: Any) -> None:
        """Keep one collected pair (ForcePoint or FsrPoint)."""
        ...

    def review(self, result: CalibrationResult) -> None:
        """The fit is done: `result()` returns it from now on."""
        ...


def unattended_answer(e: ExpectedInput) -> float | bool | None:
    """What a run with nobody at it answers (the emulator's, a test's, `--auto`): the step's
    suggested number, a confirmation, or nothing; ValueError for a number with none
    suggested."""
    if e.kind is InputKind.NUMBER:
        if e.suggested is None:
            raise ValueError(f"a step that needs a number in {e.unit} suggests none: it needs "
                             "someone to answer it")
        return e.suggested
    return True if e.kind is InputKind.CONFIRM else None


def check_input(e: ExpectedInput, value: Any) -> Any:
    """The answer a step takes for `value`; ValueError for one it does not accept."""
    if e.kind is InputKind.NONE:
        if value is not None:
            raise ValueError(f"this step takes no input, got {value!r}")
        return None
    if e.kind is InputKind.CONFIRM:
        if value not in (None, True):
            raise ValueError(f"this step takes a confirmation (True), got {value!r}")
        return True
    if isinstance(value, bool) or not isinstance(value, int | float):
        raise ValueError(f"this step needs a number in {e.unit}, got {value!r}")
    v = float(value)
    if not math.isfinite(v):
        raise ValueError(f"value must be a finite number in {e.unit}, got {value!r}")
    if (e.lo is not None and v < e.lo) or (e.hi is not None and v > e.hi):
        raise ValueError(f"value must be within [{e.lo}, {e.hi}] {e.unit}, got {v:g}")
    return v
