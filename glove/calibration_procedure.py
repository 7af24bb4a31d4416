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
the thumb CMC (Eq. 19: two angles and the lever; 64 / 48), and FSR (25, 50, 100, 200 g, each
placed five times). Steps that expect no input do the device work when advanced (a few
seconds each: run them off the UI thread) and must be advanced at once: the glove stays
armed and pressing between them. While armed, the procedure commands the glove about every
telemetry period, as the GraspRunner does; should the firmware's 300 ms watchdog release
it anyway (a host stall), the procedure fails with `state.faults` holding HEARTBEAT_TIMEOUT.
`cancel()` may be called from any thread and releases the glove.
"""

from __future__ import annotations

import datetime as dt
import math
import threading
import time
from collections.abc import Callable, Generator, Mapping
from dataclasses import dataclass, field, replace
from enum import Enum
from typing import Any, Protocol

import numpy as np

from glove import protocol as p
from glove.calibration import (
    CalibrationError,
    FitQuality,
    ForceSamples,
    FsrCalibration,
    LinearCalibration,
    TorqueSamples,
    fit_current_force,
    fit_current_torque,
    fit_fsr,
    weights_to_force_n,
)
from glove.calibration_rig import (
    FSR_TABLE_FIRST,
    CalibrationDevice,
    CalibrationRig,
    HardwareRig,
    LoadCellSample,
    actuator_index,
    fsr_index,
    read_fsr,
)
from glove.device import (
    FINGERTIP_SENSORS,
    N_ACTUATORS,
    ROTARY,
    ActuatorSetpoint,
    Command,
    DeviceError,
    Fault,
    GraspTask,
    Mode,
)
from glove.kinematics import force_ratio, stroke_range
from glove.params import DIGITS, GloveParams, default_params

PROCEDURES = ("current-force", "current-torque", "fsr")
STORE_KIND = {"current-force": "current_force", "current-torque": "current_torque",
              "fsr": "fsr"}
FAULTS_THAT_END = (Fault.OVER_FORCE | Fault.OVER_POSITION | Fault.STALL | Fault.SENSOR_RANGE
                   | Fault.HEARTBEAT_TIMEOUT | Fault.LINK_LOST)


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


@dataclass(frozen=True)
class ForcePoint:
    """One load-cell pair of a current sweep."""

    subset: str                # "fit" or "validate"
    angle_rad: float
    level: int
    target_current_a: float
    position: float            # m (linear) or rad (thumb CMC)
    current_a: float
    load_cell_n: float


@dataclass(frozen=True)
class FsrPoint:
    subset: str
    mass_g: float
    placement: int
    raw: int
    conductance_us: float


@dataclass(frozen=True)
class PlotPoint:
    x: float
    measured: float
    fitted: float
    subset: str
    group: str                 # "0°", "20°", or "25 g"
    outlier: bool


@dataclass(frozen=True)
class PlotData:
    """Measured against fitted (Figs. 5c, 6b, 7)."""

    x_label: str
    y_label: str
    points: tuple[PlotPoint, ...]
    curve_x: tuple[float, ...]
    curve_y: tuple[float, ...]


@dataclass(frozen=True)
class CalibrationResult:
    procedure: str
    kind: str                  # session-store kind
    target: str                # actuator or FSR name
    table_target: int          # CAL_TABLE target
    calibration: LinearCalibration | FsrCalibration
    quality: FitQuality
    noise_floor_pct: float | None   # repeatability of the readings (MAPE of their scatter)
    model: str
    table_x: tuple[float, ...]
    table_y: tuple[float, ...]
    plot: PlotData
    details: Mapping[str, Any] = field(default_factory=dict)

    @property
    def warnings(self) -> tuple[str, ...]:
        """What a technician should look at before accepting."""
        q, out = self.quality, []
        if self.noise_floor_pct is not None and q.mape_pct > 2.0 * self.noise_floor_pct + 0.5:
            out.append(f"the fit misses the readings by more than their own scatter "
                       f"({q.mape_pct:.1f} % against {self.noise_floor_pct:.1f} %): check "
                       f"that the load cell or weights sat firmly")
        if len(q.outliers) > 0.05 * (q.n_fit + len(q.outliers)):
            out.append(f"{len(q.outliers)} readings were flagged as outliers and left out")
        return tuple(out)

    def summary(self) -> str:
        q = self.quality
        floor = "" if self.noise_floor_pct is None else \
            f" (reading scatter {self.noise_floor_pct:.2f} %)"
        text = (f"{self.procedure} {self.target}: held-out MAPE {q.mape_pct:.2f} %{floor}, "
                f"max error {q.max_error:.3f} {q.units}, {q.n_fit} fit / {q.n_validate} "
                f"validation pairs, {len(q.outliers)} outliers, model {self.model}")
        return text + "".join(f". Warning: {w}" for w in self.warnings)

    def coefficients(self) -> dict[str, Any]:
        """This target's entry in the stored coefficients (JSON numbers, lists, strings)."""
        q = self.quality
        c: dict[str, Any] = {
            "model": self.model, "table_target": self.table_target,
            "table_x": list(self.table_x), "table_y": list(self.table_y),
            "mape_pct": q.mape_pct, "max_error": q.max_error, "n_fit": q.n_fit,
            "n_validate": q.n_validate, "outliers": list(q.outliers),
            "noise_floor_pct": self.noise_floor_pct,
            "calibrated_at": dt.datetime.now(dt.UTC).strftime("%Y-%m-%dT%H:%M:%SZ"),
            **dict(self.details)}
        cal = self.calibration
        if isinstance(cal, LinearCalibration):
            c.update(gain_per_a=cal.gain, quadratic_per_a2=cal.quadratic, offset=cal.offset,
                     current_range_a=list(cal.current_range_a), unit=cal.unit)
        else:
            c.update(c_siemens=cal.c_siemens, n=cal.n, curvature_per_n=cal.curvature_per_n,
                     unit="N")
        return c


class CalibrationStore(Protocol):
    """What save() needs of `sessions.store.SessionStore`."""

    def register_glove(self, identity: str, firmware_version: str) -> Any: ...

    def active_calibrations(self, glove_identity: str) -> Mapping[str, Any]: ...

    def add_calibration(self, glove_identity: str, kind: str, coefficients: Mapping[str, Any],
                        *, operator: str, mape_pct: float | None = None,
                        max_error: float | None = None, n_fit: int | None = None,
                        n_validate: int | None = None, activate: bool = True) -> Any: ...


@dataclass(frozen=True)
class SweepPlan:
    """A current sweep: per angle, `levels` currents; levels in fit_levels go to the fitting
    set, the others (interleaved, so validation interpolates) to the held-out set."""

    angles_deg: tuple[float, ...]
    levels: int
    fit_levels: tuple[int, ...]
    fit_samples: int
    validate_samples: int
    low_frac: float = 0.15       # lowest level: this share of the force limit (current table)
    high_frac: float = 0.9
    settle_min_s: float = 1.0
    settle_max_s: float = 10.0
    approach_max_s: float = 20.0
    sample_spacing_s: float = 0.02

    def __post_init__(self) -> None:
        if not self.angles_deg or any(not 0 <= a < 80 for a in self.angles_deg):
            raise ValueError(f"angles_deg must be in [0, 80), got {self.angles_deg}")
        if self.levels < 2 or not set(self.fit_levels) < set(range(self.levels)):
            raise ValueError(f"fit_levels must be a proper subset of 0..{self.levels - 1}, "
                             f"got {self.fit_levels}")
        if self.fit_samples < 1 or self.validate_samples < 1:
            raise ValueError("fit_samples and validate_samples must be at least 1")
        if not 0 < self.low_frac < self.high_frac <= 1:
            raise ValueError(f"need 0 < low_frac < high_frac <= 1, got {self.low_frac}, "
                             f"{self.high_frac}")

    @property
    def n_fit(self) -> int:
        return len(self.angles_deg) * len(self.fit_levels) * self.fit_samples

    @property
    def n_validate(self) -> int:
        n_val_levels = self.levels - len(self.fit_levels)
        return len(self.angles_deg) * n_val_levels * self.validate_samples


# Paper Sec. 3.1: 135 fit / 90 validation pairs at three angles; 64 / 48 at two for the thumb.
# Many levels with few readings each: the current reading's error is shared by the readings
# of one level, so distinct levels, not repeats, make a fit (and its validation) trustworthy.
LINEAR_PLAN = SweepPlan(angles_deg=(0.0, 20.0, 40.0), levels=10, fit_levels=(0, 2, 4, 6, 8),
                        fit_samples=9, validate_samples=6, sample_spacing_s=0.05)
ROTARY_PLAN = SweepPlan(angles_deg=(0.0, 30.0), levels=14,
                        fit_levels=(0, 1, 3, 5, 7, 9, 11, 13), fit_samples=4,
                        validate_samples=4, sample_spacing_s=0.05)


@dataclass(frozen=True)
class FsrPlan:
    """Paper Sec. 3.2: each weight placed five times; here placements 1-3 fit, 4-5 validate,
    and every single reading is a pair (the firmware converts single readings)."""

    masses_g: tuple[float, ...] = (25.0, 50.0, 100.0, 200.0)
    placements: int = 5
    fit_placements: int = 3
    readings: int = 10
    settle_s: float = 0.2
    spacing_s: float = 0.015

    def __post_init__(self) -> None:
        if len(set(self.masses_g)) < 2 or any(m <= 0 for m in self.masses_g):
            raise ValueError(f"masses_g needs two or more positive weights, got {self.masses_g}")
        if not 1 <= self.fit_placements < self.placements:
            raise ValueError(f"fit_placements must be in 1..{self.placements - 1}")


class _Cancelled(Exception):
    pass


class _Failed(Exception):
    def __init__(self, message: str, faults: Fault = Fault.NONE) -> None:
        super().__init__(message)
        self.faults = faults


Prompt = tuple[Phase, str, str, ExpectedInput]
Body = Generator[Prompt, Any, CalibrationResult]

NONE = ExpectedInput(InputKind.NONE)
CONFIRM = ExpectedInput(InputKind.CONFIRM)


def _one(axis: int, mode: Mode, value: float = 0.0) -> Command:
    sp = [ActuatorSetpoint(Mode.OFF)] * N_ACTUATORS
    sp[axis] = ActuatorSetpoint(mode, value)
    return Command(tuple(sp))


def _interp(x: tuple[float, ...], y: tuple[float, ...], v: float) -> float:
    """The firmware's piecewise-linear table, linear beyond the ends (control.cpp)."""
    i = 1
    while i < len(x) - 1 and v > x[i]:
        i += 1
    t = (v - x[i - 1]) / (x[i] - x[i - 1])
    return y[i - 1] + t * (y[i] - y[i - 1])


def _repeatability_pct(values: list[float], groups: list[Any]) -> float | None:
    """MAPE of readings around their group's mean (the noise a perfect fit still shows)."""
    errs: list[float] = []
    for g in set(groups):
        v = np.array([x for x, k in zip(values, groups, strict=True) if k == g])
        if len(v) < 2 or abs(v.mean()) < 1e-12:
            continue
        errs.extend(np.abs(v - v.mean()) / abs(v.mean()) * math.sqrt(len(v) / (len(v) - 1)))
    return float(np.mean(errs) * 100.0) if errs else None


class CalibrationProcedure:
    """One guided procedure on one actuator or FSR. Thread-safe: one thread advances, any
    thread may read `state` or call `cancel()`."""

    def __init__(self, procedure: str, target: str, device: CalibrationDevice,
                 rig: CalibrationRig, make_body: Callable[[CalibrationProcedure], Body],
                 n_steps: int, params: GloveParams | None = None) -> None:
        self.procedure = procedure
        self.target = target
        self.device = device
        self.rig = rig
        self._lock = threading.Lock()
        self._cancel = threading.Event()
        self._result: CalibrationResult | None = None
        self._force_points: list[ForcePoint] = []
        self._fsr_points: list[FsrPoint] = []
        self._state = ProcedureState(procedure, target, 0, n_steps, Phase.SETUP, "", "", NONE,
                                     0, 0)
        self._n_steps = n_steps
        self._params = params or default_params()
        self._body = make_body(self)
        self._prime()

    # --- constructors ----------------------------------------------------------------------

    @classmethod
    def current_force(cls, device: CalibrationDevice, rig: CalibrationRig, digit: str, *,
                      params: GloveParams | None = None, plan: SweepPlan = LINEAR_PLAN
                      ) -> CalibrationProcedure:
        if digit not in DIGITS:
            raise ValueError(f"digit must be one of {', '.join(DIGITS)}, got {digit!r}")
        prm = params or default_params()
        axis = actuator_index(digit)
        n = 2 + len(plan.angles_deg) * (1 + plan.levels + 1)
        return cls("current-force", digit, device, rig,
                   lambda pr: pr._sweep_body(axis, plan, prm, lever_m=None), n, prm)

    @classmethod
    def current_torque(cls, device: CalibrationDevice, rig: CalibrationRig, *,
                       params: GloveParams | None = None, plan: SweepPlan = ROTARY_PLAN
                       ) -> CalibrationProcedure:
        prm = params or default_params()
        n = 3 + len(plan.angles_deg) * (1 + plan.levels + 1)
        return cls("current-torque", "thumb_cmc", device, rig,
                   lambda pr: pr._sweep_body(ROTARY, plan, prm, lever_m=0.0), n, prm)

    @classmethod
    def fsr(cls, device: CalibrationDevice, rig: CalibrationRig, sensor: str, *,
            params: GloveParams | None = None, plan: FsrPlan = FsrPlan()
            ) -> CalibrationProcedure:
        fsr_index(sensor)
        prm = params or default_params()
        n = 2 + len(plan.masses_g) * plan.placements
        return cls("fsr", sensor, device, rig, lambda pr: pr._fsr_body(sensor, plan, prm), n, prm)

    # --- the step machine ------------------------------------------------------------------

    @property
    def state(self) -> ProcedureState:
        return self._state

    @property
    def points(self) -> tuple[ForcePoint, ...] | tuple[FsrPoint, ...]:
        """The pairs collected so far."""
        if self.procedure == "fsr":
            return tuple(self._fsr_points)
        return tuple(self._force_points)

    def _prime(self) -> None:
        self._run(lambda: next(self._body))

    def advance(self, value: float | bool | None = None) -> ProcedureState:
        """Answer the current step and run to the next one. Raises ValueError (state
        unchanged) for a value the step does not accept."""
        with self._lock:
            s = self._state
            if s.finished:
                raise ValueError(f"the procedure is {s.phase.value}: nothing to advance")
            answer = self._check_input(s.expects, value)
            self._run(lambda: self._body.send(answer))
            return self._state

    def cancel(self) -> None:
        """Stop now: the glove opens at the safe speed, nothing is stored or applied."""
        self._cancel.set()
        if self._lock.acquire(blocking=False):  # no step running: end it here
            try:
                if not self._state.finished:
                    self._body.close()
                    self._safe_stop()
                    self._result = None
                    self._state = replace(self._state, phase=Phase.CANCELLED,
                                          title="Cancelled", expects=NONE,
                                          instruction="Calibration cancelled. The glove opened;"
                                                      " nothing was saved.")
            finally:
                self._lock.release()

    def _check_input(self, e: ExpectedInput, value: Any) -> Any:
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

    def _run(self, step: Any) -> None:
        try:
            phase, title, text, expects = step()
        except StopIteration as stop:
            self._result = stop.value
            self._set(Phase.DONE, "Calibration accepted",
                      "Accepted. Save it to the glove's record and send it to the glove.", NONE)
            return
        except _Cancelled:
            self._safe_stop()
            self._result = None
            self._set(Phase.CANCELLED, "Cancelled",
                      "Calibration cancelled. The glove opened; nothing was saved.", NONE)
            return
        except (_Failed, CalibrationError, DeviceError, ValueError) as exc:
            self._safe_stop()
            self._set(Phase.FAILED, "Calibration failed",
                      f"{exc} Nothing was saved. Check the set-up and start again.", NONE,
                      message=str(exc),
                      faults=exc.faults if isinstance(exc, _Failed) else Fault.NONE)
            return
        self._set(phase, title, text, expects)

    def _set(self, phase: Phase, title: str, text: str, expects: ExpectedInput,
             message: str = "", faults: Fault = Fault.NONE) -> None:
        fit = sum(1 for q in self.points if q.subset == "fit")
        self._state = ProcedureState(self.procedure, self.target,
                                     min(self._state.step_index + 1, self._n_steps),
                                     self._n_steps, phase, title, text, expects, fit,
                                     len(self.points) - fit, message, faults)

    def _safe_stop(self) -> None:
        try:
            self.device.stop()
        except DeviceError:
            pass

    def _check_cancel(self) -> None:
        if self._cancel.is_set():
            raise _Cancelled()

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
                                     max_error=_max_error_in_store_units(res),
                                     n_fit=q.n_fit, n_validate=q.n_validate)

    def apply(self, device: CalibrationDevice | None = None) -> None:
        """Send the table to the firmware (it converts currents and FSR readings in every
        observation through it) and read it back."""
        res = self.result()
        apply_table(device or self.device, res.table_target, res.table_x, res.table_y)

    # --- current sweep (Eq. 18 / Eq. 19) -------------------------------------------------------

    def _sweep_body(self, axis: int, plan: SweepPlan, prm: GloveParams,
                    lever_m: float | None) -> Body:
        rotary = lever_m is not None
        name = "thumb CMC" if rotary else f"{DIGITS[axis]} finger"
        yield (Phase.SETUP, "Before you start",
               f"Calibrating the {name} actuator against the load cell. The glove will press "
               f"the {name} {'lever' if rotary else 'fingertip link'} on the load cell with "
               f"rising current. Put the glove on the bench, keep hands clear of the "
               f"linkage, and confirm when ready.", CONFIRM)
        if rotary:
            lever_mm = yield (Phase.SETUP, "Measure the lever",
                              "Measure the lever r of the thumb CMC (Eq. 19): from the rotation"
                              " axis to where the load cell touches, in millimetres.",
                              ExpectedInput(InputKind.NUMBER, "mm", 5.0, 300.0,
                                            self.rig.suggested_lever_mm))
            lever_m = float(lever_mm) * 1e-3
        table = self._read_table(axis)
        limit = prm.actuators.rotary_torque_max_nm if rotary else \
            prm.actuators.linear_force_max_n
        i_lo = _interp(table[1], table[0], plan.low_frac * limit)
        i_hi = _interp(table[1], table[0], plan.high_frac * limit)
        if not 0 < i_lo < i_hi:
            raise _Failed(f"the glove's current table gives no usable current range "
                          f"({i_lo:.3f}-{i_hi:.3f} A)")
        angles: list[float] = []
        n_ang = len(plan.angles_deg)
        for k, suggested in enumerate(plan.angles_deg):
            angle_deg = yield (
                Phase.SETUP, f"Angle {k + 1} of {n_ang}: mount the load cell",
                f"Mount the load cell under the {name} {'lever' if rotary else 'fingertip'}"
                f" at about {suggested:g}° (angle {k + 1} of {n_ang}; each angle different). "
                f"Measure the angle between the load cell and the "
                f"{'lever plane' if rotary else 'fingertip link'} and enter it in degrees.",
                ExpectedInput(InputKind.NUMBER, "deg", 0.0, 80.0, suggested))
            angle = math.radians(float(angle_deg))
            if any(abs(angle - a) < math.radians(3.0) for a in angles):
                raise _Failed(f"angle {angle_deg:g}° repeats an earlier angle: the fit needs "
                              f"{n_ang} different angles")
            angles.append(angle)
            self.rig.mount_load_cell(axis, angle)
            self._arm()
            for lvl in range(plan.levels):
                u = (lvl + k / n_ang) / (plan.levels - 1 + (n_ang - 1) / n_ang)
                target_a = i_lo + u * (i_hi - i_lo)
                subset = "fit" if lvl in plan.fit_levels else "validate"
                n = plan.fit_samples if subset == "fit" else plan.validate_samples
                yield (Phase.MEASURING, f"Angle {k + 1} of {n_ang}: current {lvl + 1} of "
                       f"{plan.levels}", f"Pressing on the load cell at {target_a * 1e3:.0f} mA"
                       f" and reading it {n} times. Keep clear of the glove.", NONE)
                setpoint = _interp(table[0], table[1], target_a)
                for s in self._hold_and_sample(axis, setpoint, target_a, plan, n,
                                               approach=lvl == 0):
                    if s is None:  # manual load cell: ask the technician, keep pressing
                        with _Holder(self.device, _one(axis, Mode.FORCE, setpoint)):
                            value = yield (Phase.MEASURING, "Read the load cell",
                                           "Read the load cell now and enter its force in "
                                           "newtons.",
                                           ExpectedInput(InputKind.NUMBER, "N", 0.0, 100.0))
                        s = self._manual_sample(axis, float(value))
                    self._force_points.append(ForcePoint(subset, angle, lvl, target_a,
                                                         s.position, s.current_a,
                                                         s.load_cell_n))
            yield (Phase.MEASURING, f"Angle {k + 1} of {n_ang} done",
                   "Opening the finger so the load cell can be moved.", NONE)
            self._release(axis)
        result = self._fit_sweep(axis, prm, lever_m)
        self._result = result
        yield (Phase.REVIEW, "Check the fit", result.summary() + ". Confirm to accept it, or "
               "cancel to discard it.", CONFIRM)
        return result

    def _read_table(self, axis: int) -> tuple[tuple[float, ...], tuple[float, ...]]:
        v = self.device.calibration_data(p.CalKind.TABLE_READ, axis)
        n = len(v) // 2
        return tuple(v[:n]), tuple(v[n:])

    def _arm(self) -> None:
        reset = getattr(self.device, "reset", None)
        if reset is None:
            raise _Failed("this device cannot be armed for calibration")
        reset(GraspTask("cylinder", "calibration"))

    def _telemetry_checked(self, axis: int) -> Any:
        t = self.device.telemetry
        faults = Fault(t.faults) & FAULTS_THAT_END
        if faults & Fault.HEARTBEAT_TIMEOUT:
            raise _Failed("the glove's 300 ms link watchdog released it (HEARTBEAT_TIMEOUT): "
                          "no command reached it in time, so this computer stalled or the "
                          "link is slow.", faults)
        if faults:
            raise _Failed(f"the glove reported {faults!r} on the "
                          f"{'thumb CMC' if axis == ROTARY else 'actuator'}", faults)
        return t

    def _press(self, axis: int, cmd: Command) -> Any:
        """One control period of the hold: command (this feeds the watchdog), check faults."""
        self.device.step(cmd)
        return self._telemetry_checked(axis)

    def _hold_and_sample(self, axis: int, setpoint: float, target_a: float, plan: SweepPlan,
                         n: int, approach: bool) -> Generator[LoadCellSample | None]:
        """Press at the setpoint until the current settles, then read n pairs (None: the
        technician must read this one), commanding before each: a step returns after one
        telemetry period, so the glove is fed at that rate, as a grasp's control loop does."""
        cmd = _one(axis, Mode.FORCE, setpoint)
        rotary = axis == ROTARY
        still = 0.005 if rotary else 1e-4          # rad/s, m/s
        t0 = time.monotonic()
        limit_s = plan.settle_max_s + (plan.approach_max_s if approach else 0.0)
        recent: list[tuple[float, float]] = []
        pos_max = self._position_max(axis)
        while True:
            self._check_cancel()
            t = self._press(axis, cmd)
            recent = [*recent[-4:], (float(t.current_a[axis]), float(t.speed[axis]))]
            elapsed = time.monotonic() - t0
            if t.position[axis] >= 0.98 * pos_max:
                raise _Failed("the actuator closed fully without meeting the load cell: "
                              "mount it under the fingertip and start again.")
            if elapsed >= plan.settle_min_s and len(recent) == 5:
                cur = [c for c, _ in recent]
                steady = np.ptp(cur) <= max(0.002, 0.015 * target_a)
                near = abs(float(np.mean(cur)) - target_a) <= max(0.004, 0.05 * target_a)
                if steady and near and max(abs(v) for _, v in recent) <= still:
                    break
            if elapsed > limit_s:
                raise _Failed(f"the current did not settle at {target_a * 1e3:.0f} mA within "
                              f"{limit_s:.0f} s: is the load cell mounted firmly?")
        for _ in range(n):
            self._check_cancel()
            pressed = time.monotonic()
            self._press(axis, cmd)
            if self.rig.manual_load_cell:
                yield None
                continue
            s = self.rig.read_load_cell(axis)
            if not s.load_cell_n > 0:
                raise _Failed(f"the load cell reads {s.load_cell_n:.3f} N while pressed: "
                              "check its cable and tare")
            yield s
            time.sleep(max(0.0, pressed + plan.sample_spacing_s - time.monotonic()))

    def _manual_sample(self, axis: int, load_cell_n: float) -> LoadCellSample:
        if not isinstance(self.rig, HardwareRig):
            raise _Failed("this rig takes no typed load-cell readings")
        return self.rig.sample_with(axis, load_cell_n)

    def _position_max(self, axis: int) -> float:
        prm = self._params
        if axis == ROTARY:
            return prm.thumb_cmc.c1_range_rad[1]
        digit = DIGITS[axis]
        return stroke_range(prm.digit(digit), prm.joint_limits).max_mm * 1e-3

    def _release(self, axis: int) -> None:
        """Open the finger, then disarm: nothing is held (so nothing need feed the watchdog)
        while the technician moves the load cell; the next angle arms again."""
        deadline = time.monotonic() + 10.0
        cmd = _one(axis, Mode.RELEASE)
        while True:
            self._check_cancel()
            self.device.step(cmd)
            if self.device.telemetry.mode[axis] == Mode.OFF:
                self.device.stop()
                return
            if time.monotonic() > deadline:
                raise _Failed("the actuator did not open within 10 s")

    def _fit_sweep(self, axis: int, prm: GloveParams, lever_m: float | None
                   ) -> CalibrationResult:
        pts = self._force_points
        fit = [q for q in pts if q.subset == "fit"]
        val = [q for q in pts if q.subset == "validate"]
        if lever_m is None:
            link = prm.digit(DIGITS[axis])

            def forces(sel: list[ForcePoint]) -> ForceSamples:
                return ForceSamples.of([q.current_a for q in sel],
                                       [q.position * 1e3 for q in sel],
                                       [q.angle_rad for q in sel],
                                       [q.load_cell_n for q in sel])

            fs, vs = forces(fit), forces(val)
            cal = fit_current_force(link, prm.joint_limits, fs, vs, model="auto")

            def scale(sel: list[ForcePoint]) -> np.ndarray:
                return force_ratio(link, prm.joint_limits,
                                   np.array([q.position * 1e3 for q in sel])) * \
                    np.cos([q.angle_rad for q in sel])

            proc, kind, details = "current-force", "current_force", {}
            y_label = "actuator force F_m (N), load cell / (R(p) cos θ)"
        else:
            def torques(sel: list[ForcePoint]) -> TorqueSamples:
                return TorqueSamples.of([q.current_a for q in sel],
                                        [q.angle_rad for q in sel], [lever_m] * len(sel),
                                        [q.load_cell_n for q in sel])

            cal = fit_current_torque(torques(fit), torques(val), model="auto")

            def scale(sel: list[ForcePoint]) -> np.ndarray:
                return 1.0 / (lever_m * np.cos([q.angle_rad for q in sel]))

            proc, kind, details = "current-torque", "current_torque", {"lever_m": lever_m}
            y_label = "torque τ (N·m), load cell · r · cos θ"
        details = {**details, "angles_deg": sorted({round(math.degrees(q.angle_rad), 2)
                                                    for q in pts})}
        out = set(cal.quality.outliers)
        plot_pts = []
        for subset, sel in (("fit", fit), ("validate", val)):
            sc = scale(sel)
            for j, q in enumerate(sel):
                plot_pts.append(PlotPoint(q.current_a, q.load_cell_n / float(sc[j]),
                                          float(cal(q.current_a)), subset,
                                          f"{math.degrees(q.angle_rad):.0f}°",
                                          subset == "fit" and j in out))
        if lever_m is not None:
            vs = [q for q in plot_pts if q.subset == "validate"]
            details["max_error_nm"] = max(abs(q.measured - q.fitted) for q in vs)
        tx, ty = cal.table()
        cx = np.linspace(0.0, tx[-1], 40)
        plot = PlotData("motor current (A)", y_label, tuple(plot_pts),
                        tuple(float(v) for v in cx), tuple(float(v) for v in cal(cx)))
        floor = _repeatability_pct([q.load_cell_n for q in val],
                                   [(q.angle_rad, q.level) for q in val])
        model = "quadratic" if cal.quadratic != 0.0 else "linear"
        return CalibrationResult(proc, kind, cal.actuator, axis, cal, cal.quality, floor,
                                 model, tx, ty, plot, details)

    # --- FSR (Sec. 3.2) --------------------------------------------------------------------

    def _fsr_body(self, sensor: str, plan: FsrPlan, prm: GloveParams) -> Body:
        j = fsr_index(sensor)
        yield (Phase.SETUP, "Before you start",
               f"Calibrating the {sensor} fingertip FSR with weights of "
               f"{', '.join(f'{m:g}' for m in plan.masses_g)} g, each placed "
               f"{plan.placements} times. Lay the glove flat with the {sensor} pad facing up "
               f"and nothing touching it, then confirm.", CONFIRM)
        baseline = self._fsr_average(j, plan)
        lightest = weights_to_force_n(min(plan.masses_g))
        if baseline.conductance_us > 0 and _interp(
                *self._read_table(FSR_TABLE_FIRST + j), baseline.conductance_us) > 0.5 * lightest:
            raise _Failed(f"the {sensor} FSR reads {baseline.raw} counts with nothing on it: "
                          f"clear the pad (or check for a short) and start again")
        k = 0
        for mass in plan.masses_g:
            for placement in range(plan.placements):
                k += 1
                lift = "Lift the previous weight off. " if k > 1 else ""
                yield (Phase.MEASURING, f"{mass:g} g, placement {placement + 1} of "
                       f"{plan.placements}",
                       f"{lift}Place the {mass:g} g weight on the centre of the {sensor} FSR "
                       f"and let go. Confirm when it rests still.", CONFIRM)
                self.rig.place_weight(j, mass)
                self._sleep(plan.settle_s)
                subset = "fit" if placement < plan.fit_placements else "validate"
                for s in self._fsr_readings(j, plan):
                    if s.raw <= 0:
                        raise _Failed(f"the {sensor} FSR reads nothing with {mass:g} g on it: "
                                      "check its cable")
                    self._fsr_points.append(FsrPoint(subset, mass, placement, s.raw,
                                                     s.conductance_us))
                self.rig.remove_weight(j)
        result = self._fit_fsr(sensor, j, prm)
        self._result = result
        yield (Phase.REVIEW, "Check the fit", "Lift the last weight off. " + result.summary()
               + ". Confirm to accept it, or cancel to discard it.", CONFIRM)
        return result

    def _sleep(self, s: float) -> None:
        deadline = time.monotonic() + s
        while time.monotonic() < deadline:
            self._check_cancel()
            time.sleep(min(0.02, max(0.0, deadline - time.monotonic())))

    def _fsr_readings(self, j: int, plan: FsrPlan) -> list[Any]:
        out = []
        for _ in range(plan.readings):
            self._check_cancel()
            out.append(read_fsr(self.device, j))
            time.sleep(plan.spacing_s)
        return out

    def _fsr_average(self, j: int, plan: FsrPlan) -> Any:
        rs = self._fsr_readings(j, plan)
        raw = int(round(float(np.mean([r.raw for r in rs]))))
        return replace(rs[0], raw=raw,
                       conductance_us=float(np.mean([r.conductance_us for r in rs])))

    def _fit_fsr(self, sensor: str, j: int, prm: GloveParams) -> CalibrationResult:
        fit = [q for q in self._fsr_points if q.subset == "fit"]
        val = [q for q in self._fsr_points if q.subset == "validate"]
        cal = fit_fsr(sensor, prm.sensors, [q.raw for q in fit],
                      weights_to_force_n([q.mass_g for q in fit]), [q.raw for q in val],
                      weights_to_force_n([q.mass_g for q in val]), model="auto")
        out = set(cal.quality.outliers)
        plot_pts = []
        for subset, sel in (("fit", fit), ("validate", val)):
            for i, q in enumerate(sel):
                plot_pts.append(PlotPoint(float(q.raw), float(weights_to_force_n(q.mass_g)),
                                          float(cal.force_n([q.raw])[0]), subset,
                                          f"{q.mass_g:g} g", subset == "fit" and i in out))
        tx, ty = cal.table()
        raws = np.array([q.raw for q in self._fsr_points], float)
        cx = np.linspace(max(1.0, raws.min() * 0.9), min(raws.max() * 1.01, 4094.0), 40)
        plot = PlotData("FSR ADC reading (counts)", "fingertip force (N)", tuple(plot_pts),
                        tuple(float(v) for v in cx), tuple(float(v) for v in cal.force_n(cx)))
        val_force = cal.force_n([q.raw for q in val])
        floor = _repeatability_pct([float(f) for f in val_force], [q.mass_g for q in val])
        details = {"masses_g": sorted({q.mass_g for q in self._fsr_points})}
        return CalibrationResult("fsr", "fsr", sensor, FSR_TABLE_FIRST + j, cal, cal.quality,
                                 floor, cal.model, tx, ty, plot, details)


class _Holder:
    """Keeps commanding (and so feeding the watchdog) while the technician types a reading."""

    def __init__(self, device: CalibrationDevice, command: Command) -> None:
        self._device, self._command = device, command
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, daemon=True, name="calib-hold")

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self._device.step(self._command)
            except DeviceError:
                return

    def __enter__(self) -> _Holder:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)


def _max_error_in_store_units(res: CalibrationResult) -> float:
    """The store keeps max_error in N (current_force, fsr) or N·m (current_torque); the fits
    report it at the load cell, so the torque fit's is taken on the torques of Eq. 19."""
    if res.kind == "current_torque":
        return float(res.details["max_error_nm"])
    return res.quality.max_error


def apply_table(device: CalibrationDevice, target: int, x: tuple[float, ...],
                y: tuple[float, ...]) -> None:
    """Upload a table and check the firmware holds exactly it (float32)."""
    device.upload_table(target, x, y)
    back = device.calibration_data(p.CalKind.TABLE_READ, target)
    want = np.array([*x, *y], np.float32)
    if len(back) != len(want) or not np.allclose(np.array(back, np.float32), want,
                                                 rtol=1e-6, atol=1e-9):
        raise DeviceError(f"table {target} read back differs from what was sent")


def apply_calibrations(device: CalibrationDevice, calibrations: Mapping[str, Any]) -> list[str]:
    """Send every table of the given stored calibrations (e.g. `store.active_calibrations`)
    to the glove, for a session that starts on a freshly booted firmware. Returns what was
    applied ("current_force:index v3", ...)."""
    applied = []
    for kind, rec in sorted(calibrations.items()):
        section = "sensors" if kind == "fsr" else "actuators"
        for name, entry in sorted(rec.coefficients.get(section, {}).items()):
            apply_table(device, int(entry["table_target"]), tuple(entry["table_x"]),
                        tuple(entry["table_y"]))
            applied.append(f"{kind}:{name} v{rec.version}")
    return applied


@dataclass(frozen=True)
class ActiveCalibration:
    """For the app: which calibration an actuator or FSR uses and how old it is."""

    kind: str
    target: str
    version: int
    mape_pct: float | None
    calibrated_at: str
    age_s: float


def describe_active(calibrations: Mapping[str, Any], now: dt.datetime | None = None
                    ) -> list[ActiveCalibration]:
    now = now or dt.datetime.now(dt.UTC)
    out = []
    for kind, rec in sorted(calibrations.items()):
        section = "sensors" if kind == "fsr" else "actuators"
        for name, entry in sorted(rec.coefficients.get(section, {}).items()):
            at = str(entry.get("calibrated_at", rec.created_at))
            when = dt.datetime.fromisoformat(at.replace("Z", "+00:00"))
            out.append(ActiveCalibration(kind, name, rec.version, entry.get("mape_pct"), at,
                                         max(0.0, (now - when).total_seconds())))
    return out


__all__ = [
    "PROCEDURES", "STORE_KIND", "ActiveCalibration", "CalibrationProcedure",
    "CalibrationResult", "CalibrationStore", "ExpectedInput", "FINGERTIP_SENSORS",
    "ForcePoint", "FsrPlan", "FsrPoint", "InputKind", "LINEAR_PLAN", "Phase", "PlotData",
    "PlotPoint", "ProcedureState", "ROTARY_PLAN", "SweepPlan", "apply_calibrations",
    "apply_table", "describe_active",
]
