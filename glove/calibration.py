"""Calibration fits (paper Sec. 3.1-3.2): current to force (Eq. 18), current to torque
(Eq. 19), and FSR reading to fingertip force through the divider circuit.

Each fit takes its fitting set and a held-out validation set and reports MAPE and maximum
error on the held-out set, flags outliers, and refuses too few or degenerate points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from glove.kinematics import force_ratio
from glove.params import JointLimits, LinkageParams, SensorParams

FloatArray = NDArray[np.float64]
GRAVITY_M_S2 = 9.80665
OUTLIER_Z = 4.0           # robust z-score (MAD) above which a point is flagged
MIN_POINTS = 6


class CalibrationError(ValueError):
    """Too few or degenerate points, or a reading outside its physical range."""


@dataclass(frozen=True)
class FitQuality:
    """Held-out quality of a fit, in the units of the measured quantity."""

    mape_pct: float
    max_error: float
    n_fit: int
    n_validate: int
    outliers: tuple[int, ...]       # indices into the fitting set, excluded from the fit
    units: str


@dataclass(frozen=True)
class LinearCalibration:
    """output = gain * current + offset, clipped at 0 (a motor pushing backwards is 0 force).

    kind: "current_force" (N per A, linear actuators) or "current_torque" (N·m per A).
    """

    kind: str
    actuator: str
    gain: float
    offset: float
    quality: FitQuality

    def __call__(self, current_a: ArrayLike) -> FloatArray:
        return np.maximum(self.gain * np.asarray(current_a, dtype=float) + self.offset, 0.0)

    def current_for(self, output: ArrayLike) -> FloatArray:
        """Inverse: the current that produces a force or torque (for the current loop)."""
        return (np.asarray(output, dtype=float) - self.offset) / self.gain


@dataclass(frozen=True)
class FsrCalibration:
    """FSR conductance G = c * F^n (the FSR-402 is close to conductance proportional to force),
    read through a divider: V = Vcc * Rpd / (Rpd + R_fsr)."""

    sensor: str
    c_siemens: float
    n: float
    circuit: SensorParams
    quality: FitQuality

    def force_n(self, adc: ArrayLike) -> FloatArray:
        g = fsr_conductance(np.asarray(adc, dtype=float), self.circuit)
        return np.where(g > 0, (np.maximum(g, 0.0) / self.c_siemens) ** (1.0 / self.n), 0.0)


# --- helpers ---------------------------------------------------------------------------

def _arr(name: str, v: ArrayLike) -> FloatArray:
    a = np.asarray(v, dtype=float).ravel()
    if not np.all(np.isfinite(a)):
        raise CalibrationError(f"{name} holds a non-finite value")
    return a


def _same_len(**arrays: FloatArray) -> int:
    lens = {k: len(v) for k, v in arrays.items()}
    if len(set(lens.values())) != 1:
        raise CalibrationError(f"inputs must have equal lengths, got {lens}")
    return next(iter(lens.values()))


def _robust_outliers(residual: FloatArray) -> NDArray[np.bool_]:
    med = np.median(residual)
    mad = np.median(np.abs(residual - med)) * 1.4826
    if mad <= 1e-12:
        return np.zeros(len(residual), bool)
    return np.abs(residual - med) / mad > OUTLIER_Z


def mape_pct(predicted: ArrayLike, measured: ArrayLike) -> float:
    p, m = np.asarray(predicted, float), np.asarray(measured, float)
    keep = np.abs(m) > 1e-9
    if not np.any(keep):
        raise CalibrationError("MAPE needs measured values different from zero")
    return float(np.mean(np.abs(p[keep] - m[keep]) / np.abs(m[keep])) * 100.0)


def _fit_scaled_linear(current: FloatArray, scale: FloatArray, measured: FloatArray
                       ) -> tuple[float, float, NDArray[np.bool_]]:
    """Fit measured = (gain * I + offset) * scale, then refit without flagged outliers."""
    if len(current) < MIN_POINTS:
        raise CalibrationError(f"need at least {MIN_POINTS} points to fit, got {len(current)}")
    if np.ptp(current) < 1e-6:
        raise CalibrationError("currents are all the same: a fit needs a spread of currents")
    if np.any(scale <= 0):
        raise CalibrationError("the load cell must face the link (angle below 90 degrees)")
    # Relative residuals (each row divided by its reading, floored): load-cell noise grows
    # with force, and MAPE, the reported error, is relative too.
    w = 1.0 / np.maximum(np.abs(measured), 0.02 * np.max(np.abs(measured)))
    a = np.stack([current * scale, scale], axis=1)
    if np.linalg.matrix_rank(a) < 2:
        raise CalibrationError("degenerate points: current and geometry are collinear")
    sol, *_ = np.linalg.lstsq(a * w[:, None], measured * w, rcond=None)
    out = _robust_outliers((measured - a @ sol) * w)
    if np.count_nonzero(~out) < MIN_POINTS:
        raise CalibrationError("too many outliers: fewer than the minimum points remain")
    if np.any(out):
        keep = ~out
        sol, *_ = np.linalg.lstsq(a[keep] * w[keep, None], measured[keep] * w[keep], rcond=None)
    if sol[0] <= 0:
        raise CalibrationError("force does not rise with current: check the wiring and load cell")
    return float(sol[0]), float(sol[1]), out


# --- current -> force, Eq. 18 ----------------------------------------------------------

@dataclass(frozen=True)
class ForceSamples:
    """Load-cell readings for a linear actuator: F_lc = F_m(I) * R(p) * cos(theta)."""

    current_a: FloatArray
    stroke_mm: FloatArray
    angle_rad: FloatArray
    load_cell_n: FloatArray

    @staticmethod
    def of(current_a: ArrayLike, stroke_mm: ArrayLike, angle_rad: ArrayLike,
           load_cell_n: ArrayLike) -> ForceSamples:
        s = ForceSamples(_arr("current_a", current_a), _arr("stroke_mm", stroke_mm),
                         _arr("angle_rad", angle_rad), _arr("load_cell_n", load_cell_n))
        _same_len(current_a=s.current_a, stroke_mm=s.stroke_mm, angle_rad=s.angle_rad,
                  load_cell_n=s.load_cell_n)
        if np.any(np.abs(s.angle_rad) >= math.pi / 2):
            raise CalibrationError("angle_rad must be within (-90, 90) degrees")
        return s

    def scale(self, link: LinkageParams, limits: JointLimits) -> FloatArray:
        return force_ratio(link, limits, self.stroke_mm) * np.cos(self.angle_rad)


def fit_current_force(link: LinkageParams, limits: JointLimits, fit: ForceSamples,
                      validate: ForceSamples) -> LinearCalibration:
    """Actuator force per current from load-cell readings through Eq. 18."""
    s_fit = fit.scale(link, limits)
    gain, offset, out = _fit_scaled_linear(fit.current_a, s_fit, fit.load_cell_n)
    s_val = validate.scale(link, limits)
    if len(validate.current_a) < 1:
        raise CalibrationError("the validation set is empty")
    pred = np.maximum(gain * validate.current_a + offset, 0.0) * s_val
    q = FitQuality(mape_pct(pred, validate.load_cell_n),
                   float(np.max(np.abs(pred - validate.load_cell_n))),
                   int(np.count_nonzero(~out)), len(validate.current_a),
                   tuple(int(i) for i in np.flatnonzero(out)), "N at the load cell")
    return LinearCalibration("current_force", link.digit, gain, offset, q)


# --- current -> torque, Eq. 19 ---------------------------------------------------------

@dataclass(frozen=True)
class TorqueSamples:
    """Thumb CMC readings: tau = F_lc * cos(theta) * r (Eq. 19)."""

    current_a: FloatArray
    angle_rad: FloatArray
    lever_m: FloatArray
    load_cell_n: FloatArray

    @staticmethod
    def of(current_a: ArrayLike, angle_rad: ArrayLike, lever_m: ArrayLike,
           load_cell_n: ArrayLike) -> TorqueSamples:
        s = TorqueSamples(_arr("current_a", current_a), _arr("angle_rad", angle_rad),
                          _arr("lever_m", lever_m), _arr("load_cell_n", load_cell_n))
        _same_len(current_a=s.current_a, angle_rad=s.angle_rad, lever_m=s.lever_m,
                  load_cell_n=s.load_cell_n)
        if np.any(s.lever_m <= 0):
            raise CalibrationError("lever_m must be a positive length")
        if np.any(np.abs(s.angle_rad) >= math.pi / 2):
            raise CalibrationError("angle_rad must be within (-90, 90) degrees")
        return s


def fit_current_torque(fit: TorqueSamples, validate: TorqueSamples,
                       actuator: str = "thumb_cmc") -> LinearCalibration:
    """Rotary actuator torque per current; the load cell reads tau / (r cos theta)."""
    s_fit = 1.0 / (fit.lever_m * np.cos(fit.angle_rad))
    gain, offset, out = _fit_scaled_linear(fit.current_a, s_fit, fit.load_cell_n)
    s_val = 1.0 / (validate.lever_m * np.cos(validate.angle_rad))
    pred = np.maximum(gain * validate.current_a + offset, 0.0) * s_val
    q = FitQuality(mape_pct(pred, validate.load_cell_n),
                   float(np.max(np.abs(pred - validate.load_cell_n))),
                   int(np.count_nonzero(~out)), len(validate.current_a),
                   tuple(int(i) for i in np.flatnonzero(out)), "N at the load cell")
    return LinearCalibration("current_torque", actuator, gain, offset, q)


# --- FSR -------------------------------------------------------------------------------

def adc_full_scale(circuit: SensorParams) -> int:
    return (1 << circuit.adc_bits) - 1


def fsr_conductance(adc: FloatArray, circuit: SensorParams) -> FloatArray:
    """FSR conductance (S) from the ADC count of the divider (0 where no current flows)."""
    v = adc / adc_full_scale(circuit) * circuit.adc_ref_v
    v = np.clip(v, 0.0, circuit.fsr_supply_v * (1 - 1e-9))
    # V = Vcc * Rpd / (Rpd + R)  =>  G = 1/R = V / (Rpd * (Vcc - V))
    return v / (circuit.fsr_pulldown_ohm * (circuit.fsr_supply_v - v))


def fsr_adc(force_n: ArrayLike, c_siemens: float, n: float, circuit: SensorParams) -> FloatArray:
    """Forward model: the ADC count an FSR with G = c F^n gives (used by the emulator)."""
    g = c_siemens * np.maximum(np.asarray(force_n, float), 0.0) ** n
    v = circuit.fsr_supply_v * g * circuit.fsr_pulldown_ohm / (1 + g * circuit.fsr_pulldown_ohm)
    return v / circuit.adc_ref_v * adc_full_scale(circuit)


def weights_to_force_n(mass_g: ArrayLike) -> FloatArray:
    return np.asarray(mass_g, dtype=float) * 1e-3 * GRAVITY_M_S2


def fit_fsr(sensor: str, circuit: SensorParams, fit_adc: ArrayLike, fit_force_n: ArrayLike,
            val_adc: ArrayLike, val_force_n: ArrayLike) -> FsrCalibration:
    """Fit log G = log c + n log F on loaded readings (the paper's 25-200 g weights)."""
    adc, force = _arr("fit_adc", fit_adc), _arr("fit_force_n", fit_force_n)
    vadc, vforce = _arr("val_adc", val_adc), _arr("val_force_n", val_force_n)
    _same_len(fit_adc=adc, fit_force_n=force)
    _same_len(val_adc=vadc, val_force_n=vforce)
    full = adc_full_scale(circuit)
    if np.any((adc < 0) | (adc > full)) or np.any((vadc < 0) | (vadc > full)):
        raise CalibrationError(f"ADC readings must lie in [0, {full}]")
    if np.any(force <= 0) or np.any(vforce <= 0):
        raise CalibrationError("every calibration force must be positive (a weight on the FSR)")
    if np.any(adc <= 0):
        raise CalibrationError("an ADC reading of 0 under load: the FSR is not connected")
    if np.any(adc >= full):
        raise CalibrationError("an ADC reading at full scale: the divider is saturated")
    if len(np.unique(np.round(force, 9))) < 2:
        raise CalibrationError("need at least two different weights to fit the FSR")
    if len(adc) < 4:
        raise CalibrationError(f"need at least 4 readings to fit the FSR, got {len(adc)}")
    x, y = np.log(force), np.log(fsr_conductance(adc, circuit))
    a = np.stack([np.ones_like(x), x], axis=1)
    sol, *_ = np.linalg.lstsq(a, y, rcond=None)
    out = _robust_outliers(y - a @ sol)
    if np.any(out) and np.count_nonzero(~out) >= 4:
        sol, *_ = np.linalg.lstsq(a[~out], y[~out], rcond=None)
    if sol[1] <= 0:
        raise CalibrationError("FSR reading does not rise with force: check the sensor")
    cal = FsrCalibration(sensor, float(math.exp(sol[0])), float(sol[1]), circuit,
                         FitQuality(0.0, 0.0, 0, 0, (), "N"))
    pred = cal.force_n(vadc)
    q = FitQuality(mape_pct(pred, vforce), float(np.max(np.abs(pred - vforce))),
                   int(np.count_nonzero(~out)), len(vadc),
                   tuple(int(i) for i in np.flatnonzero(out)), "N at the fingertip")
    return FsrCalibration(sensor, cal.c_siemens, cal.n, circuit, q)
