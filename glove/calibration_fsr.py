"""FSR weighing (paper Sec. 3.2): the fingertip sensor under 25, 50, 100 and 200 g, each
weight placed five times, as a procedure body for the step machine; every single reading is
a pair (the firmware converts single readings)."""

from __future__ import annotations

import time
from dataclasses import dataclass, replace

import numpy as np

from glove.calibration import adc_full_scale, fit_fsr, weights_to_force_n
from glove.calibration_results import (
    CalibrationResult,
    FsrPoint,
    PlotData,
    PlotPoint,
    repeatability_pct,
)
from glove.calibration_rig import FsrSample, fsr_index, interp_table, read_fsr, read_table
from glove.calibration_steps import CONFIRM, Body, Phase, ProcedureContext, StepFailed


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



def n_fsr_steps(plan: FsrPlan) -> int:
    """Planned steps: set-up, one per placement, review."""
    return 2 + len(plan.masses_g) * plan.placements


def fsr_body(ctx: ProcedureContext, sensor: str, plan: FsrPlan) -> Body:
    """The steps of weighing one fingertip FSR."""
    j = fsr_index(sensor)
    table_target = ctx.limits.cal_table_fsr_first + j
    yield (Phase.SETUP, "Before you start",
           f"Calibrating the {sensor} fingertip FSR with weights of "
           f"{', '.join(f'{m:g}' for m in plan.masses_g)} g, each placed "
           f"{plan.placements} times. Lay the glove flat with the {sensor} pad facing up "
           f"and nothing touching it, then confirm.", CONFIRM)
    baseline = _average(ctx, j, plan)
    lightest = weights_to_force_n(min(plan.masses_g))
    if baseline.conductance_us > 0 and interp_table(
            *read_table(ctx.device, table_target), baseline.conductance_us) > 0.5 * lightest:
        raise StepFailed(f"the {sensor} FSR reads {baseline.raw} counts with nothing on it: "
                         f"clear the pad (or check for a short) and start again")
    points: list[FsrPoint] = []
    k = 0
    for mass in plan.masses_g:
        for placement in range(plan.placements):
            k += 1
            lift = "Lift the previous weight off. " if k > 1 else ""
            yield (Phase.MEASURING, f"{mass:g} g, placement {placement + 1} of "
                   f"{plan.placements}",
                   f"{lift}Place the {mass:g} g weight on the centre of the {sensor} FSR "
                   f"and let go. Confirm when it rests still.", CONFIRM)
            ctx.rig.place_weight(j, mass)
            ctx.sleep(plan.settle_s)
            subset = "fit" if placement < plan.fit_placements else "validate"
            for s in _readings(ctx, j, plan):
                if s.raw <= 0:
                    raise StepFailed(f"the {sensor} FSR reads nothing with {mass:g} g on it: "
                                     "check its cable")
                point = FsrPoint(subset, mass, placement, s.raw, s.conductance_us)
                points.append(point)
                ctx.add_point(point)
            ctx.rig.remove_weight(j)
    result = fit_fsr_points(ctx, sensor, points)
    ctx.review(result)
    yield (Phase.REVIEW, "Check the fit", "Lift the last weight off. " + result.summary()
           + ". Confirm to accept it, or cancel to discard it.", CONFIRM)
    return result


def _readings(ctx: ProcedureContext, j: int, plan: FsrPlan) -> list[FsrSample]:
    out = []
    for _ in range(plan.readings):
        ctx.check_cancel()
        out.append(read_fsr(ctx.device, j))
        time.sleep(plan.spacing_s)
    return out


def _average(ctx: ProcedureContext, j: int, plan: FsrPlan) -> FsrSample:
    rs = _readings(ctx, j, plan)
    raw = int(round(float(np.mean([r.raw for r in rs]))))
    return replace(rs[0], raw=raw,
                   conductance_us=float(np.mean([r.conductance_us for r in rs])))


def fit_fsr_points(ctx: ProcedureContext, sensor: str, points: list[FsrPoint]
                   ) -> CalibrationResult:
    """Fit the FSR's force curve to the weighed pairs, with plot data and the readings'
    own scatter."""
    sensors = ctx.params.sensors
    j = fsr_index(sensor)
    fit = [q for q in points if q.subset == "fit"]
    val = [q for q in points if q.subset == "validate"]
    cal = fit_fsr(sensor, sensors, [q.raw for q in fit],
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
    raws = np.array([q.raw for q in points], float)
    top = adc_full_scale(sensors) - 1.0           # below the pinned full-scale reading
    cx = np.linspace(max(1.0, raws.min() * 0.9), min(raws.max() * 1.01, top), 40)
    plot = PlotData("FSR ADC reading (counts)", "fingertip force (N)", tuple(plot_pts),
                    tuple(float(v) for v in cx), tuple(float(v) for v in cal.force_n(cx)))
    val_force = cal.force_n([q.raw for q in val])
    floor = repeatability_pct([float(f) for f in val_force], [q.mass_g for q in val])
    details = {"masses_g": sorted({q.mass_g for q in points})}
    return CalibrationResult("fsr", "fsr", sensor, ctx.limits.cal_table_fsr_first + j, cal,
                             cal.quality, floor, cal.model, tx, ty, plot, details)
