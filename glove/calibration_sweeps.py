"""Current sweeps against a load cell (paper Sec. 3.1): Eq. 18 for a linear actuator, Eq. 19
for the thumb CMC, as a procedure body for the step machine.

Per load-cell angle the glove is armed and presses at rising currents (from the firmware's
current table, a share of the actuator's force limit); at each level it waits for the
current to settle and reads pairs, commanding every telemetry period so the firmware's
watchdog stays fed (as a grasp's control loop does). Between angles it opens and disarms.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Generator, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from glove.calibration import ForceSamples, TorqueSamples, fit_current_force, fit_current_torque
from glove.calibration_results import (
    CalibrationResult,
    ForcePoint,
    PlotData,
    PlotPoint,
    repeatability_pct,
)
from glove.calibration_rig import (
    CalibrationDevice,
    HardwareRig,
    LoadCellSample,
    interp_table,
    one_axis,
    read_table,
)
from glove.calibration_steps import (
    BENCH_TASK_OBJECT,
    CONFIRM,
    FAULTS_THAT_END,
    NONE,
    Body,
    ExpectedInput,
    InputKind,
    Phase,
    ProcedureContext,
    StepFailed,
)
from glove.device import (
    ROTARY,
    Command,
    DeviceError,
    Fault,
    GraspTask,
    Mode,
    Resettable,
)
from glove.fault_words import disarmed_words
from glove.kinematics import force_ratio
from glove.params import DIGITS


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
# The thumb's fit takes 12 readings per level, not the paper's 4 (192 fit pairs): its load
# cell reads 0.6-4.2 N through the 86 mm lever, where the cell's own noise is up to 2 % of a
# reading; with 4, the fit's error reached 1.27 x its noise floor on some plants.
# The thumb holds each level 2.5 s before reading, not 1 s: after each step up the CMC
# creeps back for seconds (below the encoder's resolution, held back by the gear's friction,
# so the load cell reads more than the motor's torque) while the 2 Hz current filter lags.
# Read after 1 s, the load cell still fell across a level's readings, so its early
# validation readings disagreed with the later fit readings. On 20 fresh plants (seeds
# 5000-5019, `bench.bench_calibration --plan-baseline`, both plans in one run) the drift per
# plant was -0.37 to +0.27 % (1 s: -1.71 to -0.79 %) and the fit at most 1.14 x its noise
# floor, 20 of 20 within 1.2 x (1 s: up to 1.44 x, 19 of 20); it takes 118 s, not 85 s.
# The linear sweeps drift too (-1.8 %, 10 plants), but 2.5 s neither removed it (-0.8 %)
# nor brought their fit closer to the true curve (+0.26 % and +0.38 % off on average;
# at most 1.067 and 1.076 x the floor): they keep 1 s, 29 s quicker.
LINEAR_PLAN = SweepPlan(angles_deg=(0.0, 20.0, 40.0), levels=10, fit_levels=(0, 2, 4, 6, 8),
                        fit_samples=9, validate_samples=6, sample_spacing_s=0.05)
ROTARY_PLAN = SweepPlan(angles_deg=(0.0, 30.0), levels=14,
                        fit_levels=(0, 1, 3, 5, 7, 9, 11, 13), fit_samples=12,
                        validate_samples=4, sample_spacing_s=0.05, settle_min_s=2.5)



def n_sweep_steps(plan: SweepPlan, rotary: bool) -> int:
    """Planned steps: set-up (and the lever), per angle mounting, levels and release, review."""
    return (3 if rotary else 2) + len(plan.angles_deg) * (1 + plan.levels + 1)


def sweep_body(ctx: ProcedureContext, axis: int, plan: SweepPlan) -> Body:
    """The steps of one current sweep on actuator `axis` (ROTARY: Eq. 19, with the lever)."""
    rotary = axis == ROTARY
    lever_m: float | None = None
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
                                        ctx.rig.suggested_lever_mm))
        lever_m = float(lever_mm) * 1e-3
    table = read_table(ctx.device, ctx.limits.cal_table_actuator_first + axis)
    limit = ctx.limits.force_max[axis]
    i_lo = interp_table(table[1], table[0], plan.low_frac * limit)
    i_hi = interp_table(table[1], table[0], plan.high_frac * limit)
    if not 0 < i_lo < i_hi:
        raise StepFailed(f"the glove's current table gives no usable current range "
                         f"({i_lo:.3f}-{i_hi:.3f} A)")
    points: list[ForcePoint] = []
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
            raise StepFailed(f"angle {angle_deg:g}° repeats an earlier angle: the fit needs "
                             f"{n_ang} different angles")
        angles.append(angle)
        ctx.rig.mount_load_cell(axis, angle)
        _arm(ctx.device)
        for lvl in range(plan.levels):
            u = (lvl + k / n_ang) / (plan.levels - 1 + (n_ang - 1) / n_ang)
            target_a = i_lo + u * (i_hi - i_lo)
            subset = "fit" if lvl in plan.fit_levels else "validate"
            n = plan.fit_samples if subset == "fit" else plan.validate_samples
            yield (Phase.MEASURING, f"Angle {k + 1} of {n_ang}: current {lvl + 1} of "
                   f"{plan.levels}", f"Pressing on the load cell at {target_a * 1e3:.0f} mA"
                   f" and reading it {n} times. Keep clear of the glove.", NONE)
            setpoint = interp_table(table[0], table[1], target_a)
            for s in _hold_and_sample(ctx, axis, setpoint, target_a, plan, n,
                                      approach=lvl == 0):
                if s is None:  # manual load cell: ask the technician, keep pressing
                    with _Holder(ctx.device, one_axis(axis, Mode.FORCE, setpoint)):
                        value = yield (Phase.MEASURING, "Read the load cell",
                                       "Read the load cell now and enter its force in "
                                       "newtons.",
                                       ExpectedInput(InputKind.NUMBER, "N", 0.0, 100.0))
                    s = _manual_sample(ctx, axis, float(value))
                point = ForcePoint(subset, angle, lvl, target_a, s.position, s.current_a,
                                   s.load_cell_n)
                points.append(point)
                ctx.add_point(point)
        yield (Phase.MEASURING, f"Angle {k + 1} of {n_ang} done",
               "Opening the finger so the load cell can be moved.", NONE)
        _release(ctx, axis)
    result = fit_sweep(ctx, axis, points, lever_m)
    ctx.review(result)
    yield (Phase.REVIEW, "Check the fit", result.summary() + ". Confirm to accept it, or "
           "cancel to discard it.", CONFIRM)
    return result


def _arm(device: CalibrationDevice) -> None:
    if not isinstance(device, Resettable):
        raise StepFailed("this device cannot be armed for calibration")
    device.reset(GraspTask("cylinder", BENCH_TASK_OBJECT))


def _telemetry_checked(ctx: ProcedureContext, axis: int) -> Any:
    t = ctx.device.telemetry
    faults = Fault(t.faults) & FAULTS_THAT_END
    if faults & Fault.HEARTBEAT_TIMEOUT:
        watchdog_ms = ctx.limits.heartbeat_timeout_s * 1e3
        raise StepFailed(f"the glove's {watchdog_ms:.0f} ms link watchdog released it "
                         "(HEARTBEAT_TIMEOUT): no command reached it in time, so this "
                         "computer stalled or the link is slow.", faults)
    if faults:
        where = "thumb CMC" if axis == ROTARY else "actuator"
        raise StepFailed(f"the glove stopped the sweep of the {where}: "
                         f"{disarmed_words(faults)}.", faults)
    return t


def _press(ctx: ProcedureContext, axis: int, cmd: Command) -> Any:
    """One control period of the hold: command (this feeds the watchdog), check faults."""
    ctx.device.step(cmd)
    return _telemetry_checked(ctx, axis)


def _hold_and_sample(ctx: ProcedureContext, axis: int, setpoint: float, target_a: float,
                     plan: SweepPlan, n: int, approach: bool
                     ) -> Generator[LoadCellSample | None]:
    """Press at the setpoint until the current settles, then read n pairs (None: the
    technician must read this one), commanding before each: a step returns after one
    telemetry period, so the glove is fed at that rate, as a grasp's control loop does."""
    cmd = one_axis(axis, Mode.FORCE, setpoint)
    rotary = axis == ROTARY
    still = 0.005 if rotary else 1e-4          # rad/s, m/s
    t0 = time.monotonic()
    limit_s = plan.settle_max_s + (plan.approach_max_s if approach else 0.0)
    recent: list[tuple[float, float]] = []
    pos_max = ctx.limits.position_max[axis]
    while True:
        ctx.check_cancel()
        t = _press(ctx, axis, cmd)
        recent = [*recent[-4:], (float(t.current_a[axis]), float(t.speed[axis]))]
        elapsed = time.monotonic() - t0
        if t.position[axis] >= 0.98 * pos_max:
            raise StepFailed("the actuator closed fully without meeting the load cell: "
                             "mount it under the fingertip and start again.")
        if elapsed >= plan.settle_min_s and len(recent) == 5:
            cur = [c for c, _ in recent]
            steady = np.ptp(cur) <= max(0.002, 0.015 * target_a)
            near = abs(float(np.mean(cur)) - target_a) <= max(0.004, 0.05 * target_a)
            if steady and near and max(abs(v) for _, v in recent) <= still:
                break
        if elapsed > limit_s:
            raise StepFailed(f"the current did not settle at {target_a * 1e3:.0f} mA within "
                             f"{limit_s:.0f} s: is the load cell mounted firmly?")
    for _ in range(n):
        ctx.check_cancel()
        pressed = time.monotonic()
        _press(ctx, axis, cmd)
        if ctx.rig.manual_load_cell:
            yield None
            continue
        s = ctx.rig.read_load_cell(axis)
        if not s.load_cell_n > 0:
            raise StepFailed(f"the load cell reads {s.load_cell_n:.3f} N while pressed: "
                             "check its cable and tare")
        yield s
        time.sleep(max(0.0, pressed + plan.sample_spacing_s - time.monotonic()))


def _manual_sample(ctx: ProcedureContext, axis: int, load_cell_n: float) -> LoadCellSample:
    if not isinstance(ctx.rig, HardwareRig):
        raise StepFailed("this rig takes no typed load-cell readings")
    return ctx.rig.sample_with(axis, load_cell_n)


def _release(ctx: ProcedureContext, axis: int) -> None:
    """Open the finger, then disarm: nothing is held (so nothing need feed the watchdog)
    while the technician moves the load cell; the next angle arms again."""
    deadline = time.monotonic() + 10.0
    cmd = one_axis(axis, Mode.RELEASE)
    while True:
        ctx.check_cancel()
        ctx.device.step(cmd)
        if ctx.device.telemetry.mode[axis] == Mode.OFF:
            ctx.device.stop()
            return
        if time.monotonic() > deadline:
            raise StepFailed("the actuator did not open within 10 s")


def hold_ids(points: Sequence[ForcePoint]) -> list[int]:
    """One id per (angle, level) hold: the readings of a hold share its current error."""
    ids: dict[tuple[float, int], int] = {}
    return [ids.setdefault((q.angle_rad, q.level), len(ids)) for q in points]


def settling_drift_pct(points: Sequence[ForcePoint]) -> float:
    """How far the load cell still moves across a fitting hold's readings (its linear trend
    over the hold, % of the hold's mean), averaged over the holds: near 0 when each hold was
    read after the plant settled, whatever the cell's noise."""
    fit = [q for q in points if q.subset == "fit"]
    holds: dict[int, list[float]] = {}
    for hold, q in zip(hold_ids(fit), fit, strict=True):
        holds.setdefault(hold, []).append(q.load_cell_n)
    drifts = [np.polyfit(np.arange(len(y)), y, 1)[0] * (len(y) - 1) / np.mean(y) * 100.0
              for y in holds.values() if len(y) > 1]
    if not drifts:
        raise ValueError("points: expected at least one fitting hold of two or more readings")
    return float(np.mean(drifts))


def fit_sweep(ctx: ProcedureContext, axis: int, points: list[ForcePoint],
              lever_m: float | None) -> CalibrationResult:
    """Fit Eq. 18 (lever_m None: a digit) or Eq. 19 (the thumb CMC with its lever) to the
    sweep's pairs, with plot data and the readings' own scatter."""
    prm = ctx.params
    fit = [q for q in points if q.subset == "fit"]
    val = [q for q in points if q.subset == "validate"]
    details: dict[str, Any]
    if lever_m is None:
        link = prm.digit(DIGITS[axis])

        def forces(sel: list[ForcePoint]) -> ForceSamples:
            return ForceSamples.of([q.current_a for q in sel],
                                   [q.position * 1e3 for q in sel],
                                   [q.angle_rad for q in sel],
                                   [q.load_cell_n for q in sel], hold_ids(sel))

        cal = fit_current_force(link, prm.joint_limits, forces(fit), forces(val), model="auto")

        def scale(sel: list[ForcePoint]) -> np.ndarray:
            return force_ratio(link, prm.joint_limits,
                               np.array([q.position * 1e3 for q in sel])) * \
                np.cos([q.angle_rad for q in sel])

        proc, kind, details = "current-force", "current_force", {}
        y_label = "actuator force (N)"      # the load cell / (R(p) cos θ), Eq. 18
    else:
        lever = lever_m

        def torques(sel: list[ForcePoint]) -> TorqueSamples:
            return TorqueSamples.of([q.current_a for q in sel],
                                    [q.angle_rad for q in sel], [lever] * len(sel),
                                    [q.load_cell_n for q in sel], hold_ids(sel))

        cal = fit_current_torque(torques(fit), torques(val), model="auto")

        def scale(sel: list[ForcePoint]) -> np.ndarray:
            return 1.0 / (lever * np.cos([q.angle_rad for q in sel]))

        proc, kind, details = "current-torque", "current_torque", {"lever_m": lever_m}
        y_label = "thumb torque (N·m)"      # the load cell · r · cos θ, Eq. 19
    details["angles_deg"] = sorted({round(math.degrees(q.angle_rad), 2) for q in points})
    out = set(cal.quality.outliers)
    plot_pts = []
    for subset, sel in (("fit", fit), ("validate", val)):
        sc = scale(sel)
        for j, q in enumerate(sel):
            plot_pts.append(PlotPoint(q.current_a, q.load_cell_n / float(sc[j]),
                                      float(cal(q.current_a)), subset,
                                      f"{math.degrees(q.angle_rad):.0f}°",
                                      subset == "fit" and j in out))
    # The fit's own max error is at the load cell; the glove's reading, its limits and FORCE
    # control are in actuator force (torque), which the plot's points are in (Eq. 18, 19).
    held_out = [q for q in plot_pts if q.subset == "validate"]
    worst = max(abs(q.measured - q.fitted) for q in held_out)
    details["max_error_nm" if lever_m is not None else "max_error_n"] = worst
    tx, ty = cal.table()
    cx = np.linspace(0.0, tx[-1], 40)
    plot = PlotData("motor current (A)", y_label, tuple(plot_pts),
                    tuple(float(v) for v in cx), tuple(float(v) for v in cal(cx)))
    floor = repeatability_pct([q.load_cell_n for q in val],
                              [(q.angle_rad, q.level) for q in val])
    model = "quadratic" if cal.quadratic != 0.0 else "linear"
    return CalibrationResult(proc, kind, cal.actuator,
                             ctx.limits.cal_table_actuator_first + axis, cal, cal.quality,
                             floor, model, tx, ty, plot, details)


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
