"""Guided calibration procedures (paper Sec. 3.1-3.2): a step machine a UI or the command line
drives, one `advance()` at a time.

    proc = CalibrationProcedure.current_force(device, rig, "index")
    while not proc.state.finished:
        s = proc.state                       # instruction, what input it expects
        proc.advance(value_for(s))           # None / a number in s.expects.unit / True
    result = proc.result()                   # fit, held-out quality, plot data
    proc.save(store, identity, operator)     # a new version in the session store
    proc.apply(device)                       # firmware table (and so the observations)

Procedures: current-force of one linear actuator (Eq. 18: a current sweep pressing on a load
cell at three angles the technician enters; 135 fit / 90 validation pairs), current-torque of
the thumb CMC (Eq. 19: two angles and the lever; 192 / 48, three times the paper's readings per
fit level, `glove.calibration_sweeps`), and FSR (25, 50, 100, 200 g, each
placed five times). Steps that expect no input do the device work when advanced (a few
seconds each: run them off the UI thread) and must be advanced at once: the glove stays
armed and pressing between them. While armed, the procedure commands the glove about every
telemetry period, as the GraspRunner does; should the firmware's 300 ms watchdog release
it anyway (a host stall), the procedure fails with `state.faults` holding HEARTBEAT_TIMEOUT.
`cancel()` may be called from any thread and releases the glove.

The modules: `glove.calibration_steps` (step types and the procedure-to-target table),
`glove.calibration_sweeps` (current sweeps, Eqs. 18-19), `glove.calibration_fsr` (FSR
weighing), `glove.calibration_results` (results, plot data, firmware tables); this one is
the step machine, and re-exports their public names.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import replace
from typing import Any

from glove.calibration import CalibrationError
from glove.calibration_fsr import FsrPlan, fsr_body, n_fsr_steps
from glove.calibration_results import (
    ActiveCalibration,
    CalibrationResult,
    CalibrationStore,
    ForcePoint,
    FsrPoint,
    PlotData,
    PlotPoint,
    apply_calibrations,
    apply_table,
    describe_active,
    max_error_in_store_units,
)
from glove.calibration_rig import (
    CalibrationDevice,
    CalibrationRig,
    actuator_index,
    fsr_index,
)
from glove.calibration_rig import interp_table as _interp
from glove.calibration_steps import (
    NONE,
    PROCEDURE_TARGETS,
    PROCEDURES,
    STORE_KIND,
    Body,
    ExpectedInput,
    InputKind,
    Phase,
    ProcedureState,
    StepCancelled,
    StepFailed,
    SteppedProcedure,
    check_target,
)
from glove.calibration_sweeps import (
    LINEAR_PLAN,
    ROTARY_PLAN,
    SweepPlan,
    n_sweep_steps,
    sweep_body,
)
from glove.device import FINGERTIP_SENSORS, ROTARY, DeviceError, Fault
from glove.limits import DeviceLimits, limits_of
from glove.params import DIGITS, GloveParams, default_params


class CalibrationProcedure(SteppedProcedure):
    """One guided procedure on one actuator or FSR. Thread-safe: one thread advances, any
    thread may read `state` or call `cancel()` (`SteppedProcedure`); a cancel stores and
    applies nothing."""

    _device: CalibrationDevice

    def __init__(self, procedure: str, target: str, device: CalibrationDevice,
                 rig: CalibrationRig, make_body: Callable[[CalibrationProcedure], Body],
                 n_steps: int, params: GloveParams | None = None) -> None:
        self.procedure = procedure
        self.target = target
        self._device = device
        self._rig = rig
        super().__init__()
        self._result: CalibrationResult | None = None
        self._points: list[ForcePoint | FsrPoint] = []
        self._state = ProcedureState(procedure, target, 0, n_steps, Phase.SETUP, "", "", NONE,
                                     0, 0)
        self._n_steps = n_steps
        self._params = params or default_params()
        self._limits = limits_of(self._params)
        self._body = make_body(self)
        self._prime()

    # --- constructors ----------------------------------------------------------------------

    @classmethod
    def create(cls, procedure: str, target: str, device: CalibrationDevice,
               rig: CalibrationRig, *, params: GloveParams | None = None
               ) -> CalibrationProcedure:
        """The procedure named in PROCEDURE_TARGETS for one of its targets."""
        check_target(procedure, target)
        if procedure == "current-force":
            return cls.current_force(device, rig, target, params=params)
        if procedure == "current-torque":
            return cls.current_torque(device, rig, params=params)
        return cls.fsr(device, rig, target, params=params)

    @classmethod
    def current_force(cls, device: CalibrationDevice, rig: CalibrationRig, digit: str, *,
                      params: GloveParams | None = None, plan: SweepPlan = LINEAR_PLAN
                      ) -> CalibrationProcedure:
        if digit not in DIGITS:
            raise ValueError(f"digit must be one of {', '.join(DIGITS)}, got {digit!r}")
        axis = actuator_index(digit)
        return cls("current-force", digit, device, rig,
                   lambda pr: sweep_body(pr, axis, plan), n_sweep_steps(plan, False), params)

    @classmethod
    def current_torque(cls, device: CalibrationDevice, rig: CalibrationRig, *,
                       params: GloveParams | None = None, plan: SweepPlan = ROTARY_PLAN
                       ) -> CalibrationProcedure:
        return cls("current-torque", PROCEDURE_TARGETS["current-torque"][0], device, rig,
                   lambda pr: sweep_body(pr, ROTARY, plan), n_sweep_steps(plan, True), params)

    @classmethod
    def fsr(cls, device: CalibrationDevice, rig: CalibrationRig, sensor: str, *,
            params: GloveParams | None = None, plan: FsrPlan | None = None
            ) -> CalibrationProcedure:
        fsr_index(sensor)
        plan = plan or FsrPlan()
        return cls("fsr", sensor, device, rig, lambda pr: fsr_body(pr, sensor, plan),
                   n_fsr_steps(plan), params)

    # --- what a body uses (glove.calibration_steps.ProcedureContext) -----------------------

    @property
    def device(self) -> CalibrationDevice:
        return self._device

    @property
    def rig(self) -> CalibrationRig:
        return self._rig

    @property
    def params(self) -> GloveParams:
        return self._params

    @property
    def limits(self) -> DeviceLimits:
        return self._limits

    def check_cancel(self) -> None:
        if self._cancel.is_set():
            raise StepCancelled()

    def sleep(self, seconds: float) -> None:
        if self._cancel.wait(max(0.0, seconds)):
            raise StepCancelled()

    def add_point(self, point: Any) -> None:
        self._points.append(point)

    def review(self, result: CalibrationResult) -> None:
        self._result = result

    # --- the step machine ------------------------------------------------------------------

    @property
    def points(self) -> tuple[ForcePoint | FsrPoint, ...]:
        """The pairs collected so far (ForcePoint, or FsrPoint for the FSR procedure)."""
        return tuple(self._points)

    def _prime(self) -> None:
        self._run(lambda: next(self._body))

    def _end_cancelled(self) -> None:
        self._safe_stop()
        self._result = None
        self._state = replace(self._state, phase=Phase.CANCELLED, title="Cancelled",
                              expects=NONE, instruction="Calibration cancelled. The glove "
                                                        "opened; nothing was saved.")

    def _run(self, step: Callable[[], tuple[Phase, str, str, ExpectedInput]]) -> None:
        try:
            phase, title, text, expects = step()
        except StopIteration as stop:
            self._result = stop.value
            self._set(Phase.DONE, "Calibration accepted",
                      "Accepted. Save it to the glove's record and send it to the glove.", NONE)
            return
        except StepCancelled:
            self._safe_stop()
            self._result = None
            self._set(Phase.CANCELLED, "Cancelled",
                      "Calibration cancelled. The glove opened; nothing was saved.", NONE)
            return
        except (StepFailed, CalibrationError, DeviceError, ValueError) as exc:
            self._safe_stop()
            self._set(Phase.FAILED, "Calibration failed",
                      f"{exc} Nothing was saved. Check the set-up and start again.", NONE,
                      message=str(exc),
                      faults=exc.faults if isinstance(exc, StepFailed) else Fault.NONE)
            return
        self._set(phase, title, text, expects)

    def _set(self, phase: Phase, title: str, text: str, expects: ExpectedInput,
             message: str = "", faults: Fault = Fault.NONE) -> None:
        fit = sum(1 for q in self._points if q.subset == "fit")
        self._state = ProcedureState(self.procedure, self.target,
                                     min(self._state.step_index + 1, self._n_steps),
                                     self._n_steps, phase, title, text, expects, fit,
                                     len(self._points) - fit, message, faults)

    # --- results ---------------------------------------------------------------------------

    def result(self) -> CalibrationResult:
        """The fit (in REVIEW and DONE)."""
        if self._result is None:
            raise ValueError(f"no result yet: the procedure is {self._state.phase.value}")
        return self._result

    def save(self, store: CalibrationStore, glove_identity: str, operator: str,
             firmware_version: str = "unknown") -> Any:
        """Store the accepted fit as the next version of its kind for this glove. The other
        actuators' (sensors') entries of the active version are carried over, so each
        version holds the whole glove."""
        if self._state.phase is not Phase.DONE:
            raise ValueError(f"accept the calibration first (it is {self._state.phase.value})")
        res = self.result()
        store.register_glove(glove_identity, firmware_version)
        active = store.active_calibrations(glove_identity).get(res.kind)
        section = "sensors" if res.kind == "fsr" else "actuators"
        entries = dict(active.coefficients.get(section, {})) if active is not None else {}
        entries[res.target] = res.coefficients()
        q = res.quality
        return store.add_calibration(glove_identity, res.kind, {section: entries},
                                     operator=operator, mape_pct=q.mape_pct,
                                     max_error=max_error_in_store_units(res),
                                     n_fit=q.n_fit, n_validate=q.n_validate)

    def apply(self, device: CalibrationDevice | None = None) -> None:
        """Send the table to the firmware (it converts currents and FSR readings in every
        observation through it) and read it back."""
        res = self.result()
        apply_table(device or self._device, res.table_target, res.table_x, res.table_y)


__all__ = [
    "PROCEDURES", "PROCEDURE_TARGETS", "STORE_KIND", "ActiveCalibration",
    "CalibrationProcedure", "CalibrationResult", "CalibrationStore", "ExpectedInput",
    "FINGERTIP_SENSORS", "ForcePoint", "FsrPlan", "FsrPoint", "InputKind", "LINEAR_PLAN",
    "Phase", "PlotData", "PlotPoint", "ProcedureState", "ROTARY_PLAN", "SweepPlan", "_interp",
    "apply_calibrations", "apply_table", "check_target", "describe_active",
]
