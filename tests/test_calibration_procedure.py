"""Calibration models, firmware tables and plans: pure functions, no device."""

from __future__ import annotations

import numpy as np
import pytest

from app.commands.calibrate import resolve_target
from glove.calibration import (
    CalibrationError,
    FitQuality,
    ForceSamples,
    LinearCalibration,
    fit_current_force,
    fit_fsr,
    weights_to_force_n,
)
from glove.calibration_procedure import LINEAR_PLAN, ROTARY_PLAN, FsrPlan, SweepPlan, _interp
from glove.calibration_results import ForcePoint
from glove.calibration_sweeps import settling_drift_pct
from glove.kinematics import force_ratio

pytestmark = pytest.mark.numerics   # also run on another FP path: tests/fp_paths.py

Q0 = FitQuality(0.0, 0.0, 0, 0, (), "N")


def _force_set(params, n, rng, gain, quad):
    link, lim = params.digit("index"), params.joint_limits
    current = rng.uniform(0.06, 0.36, n)
    stroke = rng.uniform(9.0, 12.5, n)
    angle = np.radians(rng.choice([0.0, 20.0, 40.0], n))
    truth = (gain * current + quad * current ** 2) * force_ratio(link, lim, stroke) * np.cos(angle)
    meas = truth * (1 + rng.normal(0, 0.01, n)) + rng.normal(0, 0.01, n)
    return ForceSamples.of(current, stroke, angle, meas)


@pytest.mark.parametrize("quad, picked", [(0.0, "linear"), (6.0, "quadratic")])
def test_auto_model_keeps_the_quadratic_term_only_when_the_data_show_it(params, quad, picked):
    rng = np.random.default_rng(11)
    fit, val = _force_set(params, 135, rng, 35.0, quad), _force_set(params, 90, rng, 35.0, quad)
    cal = fit_current_force(params.digit("index"), params.joint_limits, fit, val, model="auto")
    assert ("quadratic" if cal.quadratic else "linear") == picked
    i = np.linspace(*cal.current_range_a, 30)
    truth = 35.0 * i + quad * i * i
    assert np.max(np.abs(cal(i) - truth) / truth) < 0.02
    assert cal.quality.outliers == ()  # clean data: nothing flagged, small forces included


def test_quadratic_calibration_table_and_inverse():
    cal = LinearCalibration("current_force", "index", 34.0, -0.05, Q0, 5.0, (0.05, 0.36))
    x, y = cal.table()
    assert len(x) == 16 and x[0] == 0.0 and x[-1] == pytest.approx(1.25 * 0.36)
    assert np.all(np.diff(y) > 0)
    f = np.array([1.0, 5.0, 12.0])
    assert cal.raw(cal.current_for(f)) == pytest.approx(f)
    # Piecewise-linear through the table (as the firmware evaluates it) stays on the curve.
    i = np.linspace(0.05, 0.36, 25)
    assert [_interp(x, y, v) for v in i] == pytest.approx(cal.raw(i), abs=0.01)
    falling = LinearCalibration("current_force", "index", 10.0, 0.0, Q0, -40.0, (0.05, 0.36))
    with pytest.raises(CalibrationError, match="does not rise"):
        falling.table()


def test_quadratic_model_needs_three_currents(params):
    s = ForceSamples.of([0.1, 0.1, 0.1, 0.3, 0.3, 0.3], [10.0] * 6, [0.0] * 6,
                        [0.3, 0.31, 0.29, 0.9, 0.91, 0.89])
    with pytest.raises(CalibrationError, match="three different currents"):
        fit_current_force(params.digit("index"), params.joint_limits, s, s, model="quadratic")
    cal = fit_current_force(params.digit("index"), params.joint_limits, s, s, model="auto")
    assert cal.quadratic == 0.0


def _fsr_adc(g_s, circuit):
    v = circuit.fsr_supply_v * g_s * circuit.fsr_pulldown_ohm / (1 + g_s * circuit.fsr_pulldown_ohm)
    return np.round(v / circuit.adc_ref_v * 4095)


@pytest.mark.parametrize("truth, picked", [
    (lambda f: 70e-6 * f * (1 + 0.08 * f), "linear_quadratic"),
    (lambda f: 80e-6 * f ** 0.8, "power_law"),
])
def test_fsr_auto_model_follows_the_sensor(params, truth, picked):
    c = params.sensors
    rng = np.random.default_rng(2)
    forces = weights_to_force_n(np.repeat([25.0, 50.0, 100.0, 200.0], 15))

    def read(f):
        return _fsr_adc(truth(f) * (1 + rng.normal(0, 0.01, len(f))), c)

    cal = fit_fsr("index", c, read(forces), forces, read(forces), forces, model="auto")
    assert cal.model == picked
    probe = np.linspace(0.25, 1.96, 20)
    assert np.max(np.abs(cal.force_n(_fsr_adc(truth(probe), c)) - probe)) < 0.05
    x, y = cal.table()
    assert x[0] == 0.0 and y[-1] == pytest.approx(c.fsr_force_max_n)
    assert np.all(np.diff(x) > 0) and np.all(np.diff(y) > 0)
    assert cal.force_from_conductance(cal.conductance_s(probe)) == pytest.approx(probe)


def test_fsr_curve_turning_over_is_refused(params):
    c = params.sensors
    forces = weights_to_force_n(np.repeat([25.0, 50.0, 100.0, 200.0], 3))
    adc = _fsr_adc(90e-6 * forces * (1 - 0.2 * forces), c)
    with pytest.raises(CalibrationError, match="turns over"):
        fit_fsr("index", c, adc, forces, adc, forces, model="linear_quadratic")


def test_plans_match_the_paper():
    assert (LINEAR_PLAN.n_fit, LINEAR_PLAN.n_validate) == (135, 90)
    # The thumb's: the paper's levels and validation, 3 x its readings per fit level
    # (glove.calibration_sweeps: the load cell's noise at the thumb's small forces).
    assert (ROTARY_PLAN.n_fit, ROTARY_PLAN.n_validate) == (3 * 64, 48)
    assert len(ROTARY_PLAN.angles_deg) == 2 and len(LINEAR_PLAN.angles_deg) == 3
    fsr = FsrPlan()
    assert fsr.masses_g == (25.0, 50.0, 100.0, 200.0) and fsr.placements == 5


@pytest.mark.parametrize("kwargs, msg", [
    (dict(angles_deg=(0.0, 95.0)), "angles_deg"),
    (dict(fit_levels=(0, 1, 2, 3, 4)), "fit_levels"),
    (dict(fit_samples=0), "fit_samples"),
    (dict(low_frac=0.9, high_frac=0.5), "low_frac"),
])
def test_bad_sweep_plans_are_refused(kwargs, msg):
    base = dict(angles_deg=(0.0, 20.0), levels=5, fit_levels=(0, 2, 4), fit_samples=3,
                validate_samples=3)
    with pytest.raises(ValueError, match=msg):
        SweepPlan(**{**base, **kwargs})


def test_interp_extends_the_end_segments_like_the_firmware():
    x, y = (0.0, 1.0, 2.0), (0.0, 10.0, 30.0)
    assert _interp(x, y, 0.5) == 5.0 and _interp(x, y, 3.0) == 50.0
    assert _interp(x, y, -1.0) == -10.0


def test_cli_targets():
    assert resolve_target("current-force", None) == "middle"
    assert resolve_target("fsr", None) == "index"
    with pytest.raises(ValueError, match="--digit for fsr"):
        resolve_target("fsr", "ring")


def test_one_procedure_to_target_table():
    """current-torque calibrates the thumb CMC rotary actuator only: "thumb" is the thumb's
    linear actuator, which current-force calibrates. The app and the CLI read one table."""
    from app.calibration_session import TARGETS
    from glove.calibration_procedure import PROCEDURE_TARGETS, CalibrationProcedure

    assert PROCEDURE_TARGETS["current-torque"] == ("thumb_cmc",)
    assert "thumb" in PROCEDURE_TARGETS["current-force"]
    # The app's table is the calibrations' own, plus the patient's hand identification.
    assert all(TARGETS[k] is v for k, v in PROCEDURE_TARGETS.items())
    assert set(TARGETS) == {*PROCEDURE_TARGETS, "hand"}
    assert resolve_target("current-torque", None) == "thumb_cmc"
    with pytest.raises(ValueError, match="--digit for current-torque"):
        resolve_target("current-torque", "thumb")
    with pytest.raises(ValueError, match="current-torque must be one of thumb_cmc"):
        CalibrationProcedure.create("current-torque", "thumb", None, None)  # type: ignore[arg-type]


def test_a_procedure_uses_the_gloves_own_limits():
    """A custom parameter file reaches the procedure (its first step needs no device)."""
    from dataclasses import replace

    from glove.calibration_procedure import CalibrationProcedure, Phase
    from glove.params import default_params

    p = default_params()
    weak = replace(p, actuators=replace(p.actuators, linear_force_max_n=9.0))
    proc = CalibrationProcedure.create("current-force", "index", None, None,  # type: ignore[arg-type]
                                       params=weak)
    assert proc.state.phase is Phase.SETUP and proc.state.step_index == 1
    assert proc.params is weak and proc.limits.force_max[1] == 9.0


def _hold(level: int, readings_n: np.ndarray, subset: str = "fit") -> list[ForcePoint]:
    return [ForcePoint(subset, 0.0, level, 0.1, 0.5, 0.1, float(y)) for y in readings_n]


def test_settling_drift_is_the_trend_across_each_hold_not_its_noise():
    rng = np.random.default_rng(7)
    settled = [q for lvl in range(8) for q in _hold(lvl, 2.0 + 0.02 * rng.standard_normal(12))]
    assert abs(settling_drift_pct(settled)) < 0.5
    # Each hold falls by 1 % of its level from its first reading to its last.
    creeping = [q for lvl in range(1, 9) for q in _hold(lvl, lvl * np.linspace(1.005, 0.995, 12))]
    assert settling_drift_pct(creeping) == pytest.approx(-1.0, rel=1e-3)
    # Validation holds are not the fit's: a drifting one does not count.
    assert settling_drift_pct(settled + _hold(9, np.linspace(3.0, 2.0, 4), "validate")) \
        == pytest.approx(settling_drift_pct(settled))
    with pytest.raises(ValueError, match="points"):
        settling_drift_pct(_hold(0, np.ones(4), "validate"))
