"""Calibration fits recover a known truth, reach the noise floor, and refuse bad data."""

from __future__ import annotations

import numpy as np
import pytest

from glove.calibration import (
    CalibrationError,
    ForceSamples,
    TorqueSamples,
    fit_current_force,
    fit_current_torque,
    fit_fsr,
    fsr_adc,
    mape_pct,
    weights_to_force_n,
)
from glove.kinematics import force_ratio

pytestmark = pytest.mark.numerics   # also run on another FP path: tests/fp_paths.py

TRUE_GAIN, TRUE_OFFSET = 24.0, -0.8      # N/A, N


def _force_set(params, n, rng, outliers=0):
    link, lim = params.digit("middle"), params.joint_limits
    current = rng.uniform(0.08, 0.58, n)
    stroke = rng.choice([3.0, 7.0, 11.0], n)
    angle = np.radians(rng.choice([0.0, 20.0, 40.0], n))   # three angles, as in the paper
    truth = np.maximum(TRUE_GAIN * current + TRUE_OFFSET, 0) * force_ratio(link, lim, stroke) \
        * np.cos(angle)
    # 5 % proportional noise plus a 5 mN load-cell floor.
    meas = truth * (1 + rng.normal(0, 0.05, n)) + rng.normal(0, 0.005, n)
    meas[:outliers] += 5.0
    return ForceSamples.of(current, stroke, angle, meas), truth


def test_current_force_recovers_truth_at_noise_floor(params):
    rng = np.random.default_rng(7)
    fit, _ = _force_set(params, 135, rng)
    val, val_truth = _force_set(params, 90, rng)
    cal = fit_current_force(params.digit("middle"), params.joint_limits, fit, val)
    i = np.linspace(0.1, 0.55, 50)
    truth = TRUE_GAIN * i + TRUE_OFFSET
    assert np.max(np.abs(cal(i) - truth) / truth) < 0.05
    floor = mape_pct(val_truth, val.load_cell_n)
    assert cal.quality.mape_pct <= 1.2 * floor
    assert cal.quality.n_fit == 135 and cal.quality.n_validate == 90


def test_outliers_flagged_and_excluded(params):
    rng = np.random.default_rng(3)
    fit, _ = _force_set(params, 60, rng, outliers=3)
    val, _ = _force_set(params, 30, rng)
    cal = fit_current_force(params.digit("middle"), params.joint_limits, fit, val)
    assert set(cal.quality.outliers) == {0, 1, 2}
    assert abs(cal.gain - TRUE_GAIN) / TRUE_GAIN < 0.05


def test_current_torque_eq19():
    rng = np.random.default_rng(1)

    def make(n):
        i = rng.uniform(0.05, 0.5, n)
        ang = np.radians(rng.choice([0.0, 30.0], n))
        lever = np.full(n, 0.04)
        tau = np.maximum(0.7 * i - 0.01, 0)
        return TorqueSamples.of(i, ang, lever, tau / (lever * np.cos(ang))
                                * (1 + rng.normal(0, 0.03, n)))

    cal = fit_current_torque(make(64), make(48))
    assert abs(cal.gain - 0.7) / 0.7 < 0.05 and cal.kind == "current_torque"
    assert cal.quality.mape_pct < 5.0


def test_fsr_fit_within_0_1_n(params):
    c = params.sensors
    rng = np.random.default_rng(5)
    forces = weights_to_force_n(np.repeat([25.0, 50.0, 100.0, 200.0], 5))
    true_c, true_n = 3.0e-6, 1.1

    def read(f):
        return np.round(fsr_adc(f * (1 + rng.normal(0, 0.03, len(f))), true_c, true_n, c))

    cal = fit_fsr("index", c, read(forces), forces, read(forces), forces)
    probe = np.linspace(0.2, 2.0, 30)
    got = cal.force_n(fsr_adc(probe, true_c, true_n, c))
    assert np.max(np.abs(got - probe)) < 0.1
    assert np.all(cal.force_n([0.0]) == 0.0)


@pytest.mark.parametrize("bad, msg", [
    (dict(current_a=[0.2] * 8), "all the same"),
    (dict(n=3), "at least"),
    (dict(angle_rad=[2.0] * 8), "90"),
    (dict(load_cell_n=[float("nan")] * 8), "non-finite"),
])
def test_degenerate_force_data_refused(params, bad, msg):
    n = bad.pop("n", 8)
    base = dict(current_a=np.linspace(0.1, 0.5, n), stroke_mm=[5.0] * n, angle_rad=[0.0] * n,
                load_cell_n=np.linspace(0.2, 1.0, n))
    base.update({k: v for k, v in bad.items()})
    with pytest.raises(CalibrationError, match=msg):
        s = ForceSamples.of(**base)
        fit_current_force(params.digit("index"), params.joint_limits, s, s)


def test_degenerate_fsr_data_refused(params):
    c = params.sensors
    f = weights_to_force_n([100.0] * 5)
    with pytest.raises(CalibrationError, match="two different weights"):
        fit_fsr("index", c, [1000] * 5, f, [1000] * 5, f)
    f = weights_to_force_n([25.0, 50.0, 100.0, 200.0])
    with pytest.raises(CalibrationError, match="not connected"):
        fit_fsr("index", c, [0, 10, 20, 30], f, [10] * 4, f)


def _held_torques(rng, truth, holds: int, per_hold: int, lever: float = 0.086):
    """A sweep's readings: per hold one current level whose reading error all its readings
    share (as the firmware's current estimate over one hold), plus load-cell noise."""
    level = np.repeat(np.linspace(0.06, 0.4, holds), per_hold)
    ang = np.radians(np.tile(np.repeat([0.0, 30.0], per_hold), holds // 2 + 1)[:len(level)])
    shared = np.repeat(rng.normal(0.0, 0.0015, holds), per_hold)
    lc = truth(level) / (lever * np.cos(ang)) + rng.normal(0.0, 0.01, len(level))
    hold = np.repeat(np.arange(holds), per_hold)
    return TorqueSamples.of(level + shared, ang, np.full(len(level), lever), lc, hold)


@pytest.mark.parametrize("offset_nm", [0.0, -0.012])
def test_auto_with_holds_recovers_a_plant_with_or_without_an_offset(offset_nm):
    # The plant's own torque k (I + q I^2) goes through the origin; a gear train with static
    # friction does not. Chosen by leave-one-hold-out error among line and quadratic, each
    # with and without an offset, the fit recovers either truth over the swept currents.
    rng = np.random.default_rng(23)

    def truth(i):
        return 0.8 * (i + 0.15 * i * i) + offset_nm

    fit, val = _held_torques(rng, truth, 16, 4), _held_torques(rng, truth, 12, 4)
    cal = fit_current_torque(fit, val, model="auto")
    i = np.linspace(0.08, 0.38, 30)
    assert np.max(np.abs(cal(i) - truth(i)) / truth(i)) < 0.02
    assert cal.quality.n_fit == 64 and cal.quality.n_validate == 48
    with pytest.raises(CalibrationError, match="hold"):
        TorqueSamples.of(fit.current_a, fit.angle_rad, fit.lever_m, fit.load_cell_n,
                         np.zeros(3, int))
