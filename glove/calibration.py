"""Calibration fits (paper Sec. 3.1-3.2): current to force (Eq. 18), current to torque
(Eq. 19), and FSR reading to fingertip force through the divider circuit.

Each fit takes its fitting set and a held-out validation set and reports MAPE and maximum
error on the held-out set, flags outliers, and refuses too few or degenerate points.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from glove.kinematics import force_ratio
from glove.params import JointLimits, LinkageParams, SensorParams

FloatArray = NDArray[np.float64]
GRAVITY_M_S2 = 9.80665
OUTLIER_Z = 4.0           # robust z-score (MAD) above which a point is flagged
MIN_POINTS = 6
TABLE_POINTS = 16         # firmware CAL_TABLE holds at most 16 points (protocol.json)

# Current -> force models, linear in their coefficients: the paper's straight line, or one
# with a quadratic term (motor force rising a little faster than current, as gearbox
# efficiency climbs with load); "auto" keeps the quadratic term only where BIC says so.
ForceModel = Literal["linear", "quadratic", "auto"]
# FSR models of conductance G against force F: power law G = c F^n, or conductance
# proportional to force with a curvature term G = c F (1 + k F); "auto" keeps the one with
# the smaller residual on the fitting set (both have two coefficients).
FsrModel = Literal["power_law", "linear_quadratic", "auto"]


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
    """output = gain * I + quadratic * I^2 + offset, clipped at 0 (a motor pushing backwards
    is 0 force). Linear in its coefficients; quadratic is 0 for the paper's straight line.

    kind: "current_force" (N per A, linear actuators) or "current_torque" (N·m per A).
    current_range_a: the currents the fit saw (lowest, highest).
    """

    kind: str
    actuator: str
    gain: float
    offset: float
    quality: FitQuality
    quadratic: float = 0.0
    current_range_a: tuple[float, float] = (0.0, 0.0)

    @property
    def unit(self) -> str:
        return "N·m" if self.kind == "current_torque" else "N"

    def raw(self, current_a: ArrayLike) -> FloatArray:
        i = np.asarray(current_a, dtype=float)
        return self.gain * i + self.quadratic * i * i + self.offset

    def __call__(self, current_a: ArrayLike) -> FloatArray:
        return np.maximum(self.raw(current_a), 0.0)

    def current_for(self, output: ArrayLike) -> FloatArray:
        """Inverse: the current that produces a force or torque (for the current loop)."""
        y = np.asarray(output, dtype=float) - self.offset
        if abs(self.quadratic) < 1e-12:
            return y / self.gain
        disc = np.maximum(self.gain ** 2 + 4.0 * self.quadratic * y, 0.0)
        return (-self.gain + np.sqrt(disc)) / (2.0 * self.quadratic)

    def table(self, max_current_a: float | None = None, n_points: int = TABLE_POINTS
              ) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Piecewise-linear current (A) -> force table for the firmware (CAL_TABLE), from 0 A
        to max_current_a (default 1.25 x the highest fitted current). Beyond its last point
        the firmware extends the last segment."""
        hi = 1.25 * self.current_range_a[1] if max_current_a is None else max_current_a
        if not (math.isfinite(hi) and hi > 0):
            raise CalibrationError(f"max_current_a must be a positive current, got {hi}")
        if not 2 <= n_points <= TABLE_POINTS:
            raise CalibrationError(f"n_points must be 2..{TABLE_POINTS}, got {n_points}")
        x = np.linspace(0.0, hi, n_points)
        y = self.raw(x)
        if np.any(np.diff(y) <= 0):
            raise CalibrationError(f"the fitted {self.actuator} curve does not rise over "
                                   f"0-{hi:.3f} A: it cannot be inverted for the current loop")
        return tuple(float(v) for v in x), tuple(float(v) for v in y)


@dataclass(frozen=True)
class FsrCalibration:
    """FSR conductance against force, read through a divider: V = Vcc * Rpd / (Rpd + R_fsr).

    model "power_law": G = c * F^n; "linear_quadratic": G = c * F * (1 + k * F) (the FSR-402
    is close to conductance proportional to force; k bends it). c_siemens is in S/N^n.
    """

    sensor: str
    c_siemens: float
    n: float
    circuit: SensorParams
    quality: FitQuality
    model: str = "power_law"
    curvature_per_n: float = 0.0

    def conductance_s(self, force_n: ArrayLike) -> FloatArray:
        """Forward model: conductance (S) at a force."""
        f = np.maximum(np.asarray(force_n, dtype=float), 0.0)
        if self.model == "linear_quadratic":
            return self.c_siemens * f * (1.0 + self.curvature_per_n * f)
        return self.c_siemens * f ** self.n

    def force_from_conductance(self, g_s: ArrayLike) -> FloatArray:
        g = np.maximum(np.asarray(g_s, dtype=float), 0.0)
        if self.model == "linear_quadratic":
            k = self.curvature_per_n
            if abs(k) < 1e-12:
                return g / self.c_siemens
            disc = np.maximum(1.0 + 4.0 * k * g / self.c_siemens, 0.0)
            return (np.sqrt(disc) - 1.0) / (2.0 * k)
        return (g / self.c_siemens) ** (1.0 / self.n)

    def force_n(self, adc: ArrayLike) -> FloatArray:
        g = fsr_conductance(np.asarray(adc, dtype=float), self.circuit)
        return np.where(g > 0, self.force_from_conductance(g), 0.0)

    def table(self, n_points: int = TABLE_POINTS
              ) -> tuple[tuple[float, ...], tuple[float, ...]]:
        """Conductance (uS) -> force (N) table for the firmware, 0 to the FSR's range (denser at
        low forces, where the curve bends most)."""
        if not 2 <= n_points <= TABLE_POINTS:
            raise CalibrationError(f"n_points must be 2..{TABLE_POINTS}, got {n_points}")
        f = self.circuit.fsr_force_max_n * np.linspace(0.0, 1.0, n_points) ** 1.5
        g_us = self.conductance_s(f) * 1e6
        if np.any(np.diff(g_us) <= 0):
            raise CalibrationError(f"the fitted {self.sensor} FSR curve turns over below "
                                   f"{self.circuit.fsr_force_max_n} N")
        return tuple(float(v) for v in g_us), tuple(float(v) for v in f)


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


def _robust_outliers(residual: FloatArray, magnitude: FloatArray | None = None
                     ) -> NDArray[np.bool_]:
    """Points whose residual lies more than OUTLIER_Z robust deviations (MAD) from the median.
    With magnitude (the readings), residuals are first divided by a noise model
    sqrt(a + b * magnitude^2) fitted to them: an absolute floor (a load cell's, an ADC's)
    plus a part proportional to the reading, so small readings are not flagged for their
    larger relative noise."""
    r = residual
    if magnitude is not None and len(r) >= 12:
        rough = _robust_outliers(r)
        m2 = np.asarray(magnitude, float) ** 2
        a = np.stack([np.ones_like(m2), m2], axis=1)[~rough]
        coef, *_ = np.linalg.lstsq(a, (r[~rough] - np.median(r[~rough])) ** 2, rcond=None)
        var = np.maximum(coef[0], 0.0) + np.maximum(coef[1], 0.0) * m2
        if np.all(var > 1e-24):
            r = r / np.sqrt(var)
    med = np.median(r)
    mad = np.median(np.abs(r - med)) * 1.4826
    if mad <= 1e-12:
        return np.zeros(len(r), bool)
    return np.abs(r - med) / mad > OUTLIER_Z


def mape_pct(predicted: ArrayLike, measured: ArrayLike) -> float:
    p, m = np.asarray(predicted, float), np.asarray(measured, float)
    keep = np.abs(m) > 1e-9
    if not np.any(keep):
        raise CalibrationError("MAPE needs measured values different from zero")
    return float(np.mean(np.abs(p[keep] - m[keep]) / np.abs(m[keep])) * 100.0)


def _bic(weighted_residual: FloatArray, n_coef: int) -> float:
    n = len(weighted_residual)
    rss = max(float(np.sum(weighted_residual ** 2)), 1e-300)
    return n * math.log(rss / n) + n_coef * math.log(n)


def _weighted_lstsq(a: FloatArray, y: FloatArray, w: FloatArray) -> FloatArray:
    sol, *_ = np.linalg.lstsq(a * w[:, None], y * w, rcond=None)
    return np.asarray(sol, dtype=np.float64)


# Candidate columns of `auto` with hold groups: (name, uses I^2, uses the offset). The motor
# gives no force at zero current and the plant's Coulomb friction vanishes once the joint
# holds still on the load cell, so the offset is a candidate, not a given; real gear trains
# with static friction show one, and then the data keep it.
_CANDIDATES: tuple[tuple[bool, bool], ...] = ((False, True), (True, True), (True, False),
                                              (False, False))


def _columns(current: FloatArray, scale: FloatArray, quadratic: bool, offset: bool
             ) -> FloatArray:
    cols = [current * scale]
    if offset:
        cols.append(scale)
    if quadratic:
        cols.append(current * current * scale)
    return np.stack(cols, axis=1)


def _group_cv_error(current: FloatArray, scale: FloatArray, measured: FloatArray,
                    w: FloatArray, groups: NDArray[np.int64], quadratic: bool,
                    offset: bool) -> float:
    """Mean relative error on each hold group, predicted by a fit without that group."""
    a = _columns(current, scale, quadratic, offset)
    errs = []
    for g in np.unique(groups):
        out = groups == g
        sol = _weighted_lstsq(a[~out], measured[~out], w[~out])
        errs.append(np.abs(a[out] @ sol - measured[out]) * w[out])
    return float(np.mean(np.concatenate(errs)))


def _fit_scaled_linear(current: FloatArray, scale: FloatArray, measured: FloatArray,
                       model: ForceModel = "linear",
                       groups: NDArray[np.int64] | None = None
                       ) -> tuple[float, float, NDArray[np.bool_], float]:
    """Fit measured = (gain * I + quadratic * I^2 + offset) * scale, then refit without
    flagged outliers. Returns gain, offset, outlier mask, quadratic.

    `auto` without `groups` keeps the quadratic term where BIC says so. With `groups` (which
    hold of the sweep each reading came from) it picks, among the straight line and the
    quadratic each with and without an offset, the one with the smallest leave-one-hold-out
    error: the readings of one hold share that hold's current error, so they are not the
    independent points BIC counts, and a held-out hold is what a new current looks like.
    """
    if model not in ("linear", "quadratic", "auto"):
        raise CalibrationError(f"model must be linear, quadratic or auto, got {model!r}")
    if len(current) < MIN_POINTS:
        raise CalibrationError(f"need at least {MIN_POINTS} points to fit, got {len(current)}")
    if np.ptp(current) < 1e-6:
        raise CalibrationError("currents are all the same: a fit needs a spread of currents")
    if np.any(scale <= 0):
        raise CalibrationError("the load cell must face the link (angle below 90 degrees)")
    if groups is not None and len(groups) != len(current):
        raise CalibrationError(f"groups must have one entry per reading ({len(current)}), "
                               f"got {len(groups)}")
    # Relative residuals (each row divided by its reading, floored): load-cell noise grows
    # with force, and MAPE, the reported error, is relative too.
    w = 1.0 / np.maximum(np.abs(measured), 0.02 * np.max(np.abs(measured)))
    cols = [current * scale, scale]
    distinct = len(np.unique(np.round(current, 6)))
    if model == "quadratic" and distinct < 3:
        raise CalibrationError("a quadratic fit needs at least three different currents")
    if model == "auto" and distinct < 3:
        model = "linear"
    if model != "linear":
        cols.append(current * current * scale)
    a = np.stack(cols, axis=1)
    if np.linalg.matrix_rank(a) < a.shape[1]:
        raise CalibrationError("degenerate points: current and geometry are collinear")
    sol = _weighted_lstsq(a, measured, w)
    out = _robust_outliers(measured - a @ sol, np.abs(measured))
    if np.count_nonzero(~out) < MIN_POINTS:
        raise CalibrationError("too many outliers: fewer than the minimum points remain")
    keep = ~out
    sol = _weighted_lstsq(a[keep], measured[keep], w[keep])
    if model == "auto" and groups is not None and len(np.unique(groups[keep])) >= 4:
        g, c, s, m, wk = groups[keep], current[keep], scale[keep], measured[keep], w[keep]
        quadratic, offset = min(_CANDIDATES, key=lambda qo: _group_cv_error(
            c, s, m, wk, g, *qo))
        best = _weighted_lstsq(_columns(c, s, quadratic, offset), m, wk)
        sol = np.array([best[0], best[1] if offset else 0.0,
                        best[-1] if quadratic else 0.0])
    elif model == "auto":
        lin = _weighted_lstsq(a[keep, :2], measured[keep], w[keep])
        r_lin = (measured[keep] - a[keep, :2] @ lin) * w[keep]
        r_quad = (measured[keep] - a[keep] @ sol) * w[keep]
        if _bic(r_lin, 2) <= _bic(r_quad, 3):
            sol = np.append(lin, 0.0)
    quad = float(sol[2]) if len(sol) > 2 else 0.0
    hi = float(np.max(current[keep]))
    # The slope is linear in current: positive at 0 A and at the highest current means it
    # rises over the whole fitted range.
    if sol[0] <= 0 or sol[0] + 2.0 * quad * hi <= 0:
        raise CalibrationError("force does not rise with current: check the wiring and load cell")
    return float(sol[0]), float(sol[1]), out, quad


# --- current -> force, Eq. 18 ----------------------------------------------------------

@dataclass(frozen=True)
class ForceSamples:
    """Load-cell readings for a linear actuator: F_lc = F_m(I) * R(p) * cos(theta)."""

    current_a: FloatArray
    stroke_mm: FloatArray
    angle_rad: FloatArray
    load_cell_n: FloatArray
    hold: NDArray[np.int64] | None = None
    """Which hold of the sweep (one angle, one current level) each reading came from:
    readings of a hold share its current error. None: each reading independent."""

    @staticmethod
    def of(current_a: ArrayLike, stroke_mm: ArrayLike, angle_rad: ArrayLike,
           load_cell_n: ArrayLike, hold: ArrayLike | None = None) -> ForceSamples:
        s = ForceSamples(_arr("current_a", current_a), _arr("stroke_mm", stroke_mm),
                         _arr("angle_rad", angle_rad), _arr("load_cell_n", load_cell_n),
                         _holds(hold, len(np.atleast_1d(current_a))))
        _same_len(current_a=s.current_a, stroke_mm=s.stroke_mm, angle_rad=s.angle_rad,
                  load_cell_n=s.load_cell_n)
        if np.any(np.abs(s.angle_rad) >= math.pi / 2):
            raise CalibrationError("angle_rad must be within (-90, 90) degrees")
        return s

    def scale(self, link: LinkageParams, limits: JointLimits) -> FloatArray:
        return force_ratio(link, limits, self.stroke_mm) * np.cos(self.angle_rad)


def _holds(hold: ArrayLike | None, n: int) -> NDArray[np.int64] | None:
    if hold is None:
        return None
    h = np.asarray(hold)
    if h.shape != (n,) or not np.issubdtype(h.dtype, np.integer):
        raise CalibrationError(f"hold must hold one integer per reading ({n}), "
                               f"got shape {h.shape} of {h.dtype}")
    return h.astype(np.int64)


def _current_range(current: FloatArray, out: NDArray[np.bool_]) -> tuple[float, float]:
    kept = current[~out]
    return float(np.min(kept)), float(np.max(kept))


def _fit_and_validate(kind: str, actuator: str, fit_current: FloatArray,
                      fit_scale: FloatArray, fit_load: FloatArray, val_current: FloatArray,
                      val_scale: FloatArray, val_load: FloatArray, model: ForceModel,
                      fit_hold: NDArray[np.int64] | None = None) -> LinearCalibration:
    """Fit load = output(I) * scale (Eq. 18 or 19), then score it on the held-out set."""
    gain, offset, out, quad = _fit_scaled_linear(fit_current, fit_scale, fit_load, model,
                                                 fit_hold)
    if len(val_current) < 1:
        raise CalibrationError("the validation set is empty")
    rng = _current_range(fit_current, out)
    cal = LinearCalibration(kind, actuator, gain, offset, FitQuality(0.0, 0.0, 0, 0, (), ""),
                            quad, rng)
    pred = cal(val_current) * val_scale
    q = FitQuality(mape_pct(pred, val_load), float(np.max(np.abs(pred - val_load))),
                   int(np.count_nonzero(~out)), len(val_current),
                   tuple(int(i) for i in np.flatnonzero(out)), "N at the load cell")
    return LinearCalibration(kind, actuator, gain, offset, q, quad, rng)


def fit_current_force(link: LinkageParams, limits: JointLimits, fit: ForceSamples,
                      validate: ForceSamples, model: ForceModel = "linear"
                      ) -> LinearCalibration:
    """Actuator force per current from load-cell readings through Eq. 18."""
    return _fit_and_validate("current_force", link.digit, fit.current_a,
                             fit.scale(link, limits), fit.load_cell_n, validate.current_a,
                             validate.scale(link, limits), validate.load_cell_n, model,
                             fit.hold)


# --- current -> torque, Eq. 19 ---------------------------------------------------------

@dataclass(frozen=True)
class TorqueSamples:
    """Thumb CMC readings: tau = F_lc * cos(theta) * r (Eq. 19)."""

    current_a: FloatArray
    angle_rad: FloatArray
    lever_m: FloatArray
    load_cell_n: FloatArray
    hold: NDArray[np.int64] | None = None   # as ForceSamples.hold

    @staticmethod
    def of(current_a: ArrayLike, angle_rad: ArrayLike, lever_m: ArrayLike,
           load_cell_n: ArrayLike, hold: ArrayLike | None = None) -> TorqueSamples:
        s = TorqueSamples(_arr("current_a", current_a), _arr("angle_rad", angle_rad),
                          _arr("lever_m", lever_m), _arr("load_cell_n", load_cell_n),
                          _holds(hold, len(np.atleast_1d(current_a))))
        _same_len(current_a=s.current_a, angle_rad=s.angle_rad, lever_m=s.lever_m,
                  load_cell_n=s.load_cell_n)
        if np.any(s.lever_m <= 0):
            raise CalibrationError("lever_m must be a positive length")
        if np.any(np.abs(s.angle_rad) >= math.pi / 2):
            raise CalibrationError("angle_rad must be within (-90, 90) degrees")
        return s


def fit_current_torque(fit: TorqueSamples, validate: TorqueSamples,
                       actuator: str = "thumb_cmc", model: ForceModel = "linear"
                       ) -> LinearCalibration:
    """Rotary actuator torque per current; the load cell reads tau / (r cos theta)."""
    return _fit_and_validate("current_torque", actuator, fit.current_a,
                             1.0 / (fit.lever_m * np.cos(fit.angle_rad)), fit.load_cell_n,
                             validate.current_a,
                             1.0 / (validate.lever_m * np.cos(validate.angle_rad)),
                             validate.load_cell_n, model, fit.hold)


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


def _lstsq_without_outliers(a: FloatArray, y: FloatArray, force: FloatArray
                           ) -> tuple[FloatArray, NDArray[np.bool_], float]:
    """Least squares, outliers flagged on its residuals, then refitted without them (unless
    fewer than four points would remain). Returns the solution, the outliers, the RSS."""
    sol, *_ = np.linalg.lstsq(a, y, rcond=None)
    out = _robust_outliers(y - a @ sol, force)
    if not (np.any(out) and np.count_nonzero(~out) >= 4):
        out = np.zeros(len(y), bool)
    sol, *_ = np.linalg.lstsq(a[~out], y[~out], rcond=None)
    return np.asarray(sol, dtype=np.float64), out, float(np.sum((y[~out] - a[~out] @ sol) ** 2))


def _fit_fsr_power_law(force: FloatArray, g: FloatArray
                       ) -> tuple[float, float, float, NDArray[np.bool_], float]:
    """log G = log c + n log F. Returns c, n, k (0), outliers, relative RSS."""
    x, y = np.log(force), np.log(g)
    sol, out, rss = _lstsq_without_outliers(np.stack([np.ones_like(x), x], axis=1), y, force)
    return float(math.exp(sol[0])), float(sol[1]), 0.0, out, rss


def _fit_fsr_linear_quadratic(force: FloatArray, g: FloatArray
                              ) -> tuple[float, float, float, NDArray[np.bool_], float]:
    """G = c F + c k F^2 with relative residuals. Returns c, n (1), k, outliers, relative RSS."""
    a = np.stack([force, force * force], axis=1) / g[:, None]
    sol, out, rss = _lstsq_without_outliers(a, np.ones_like(g), force)
    c = float(sol[0])
    if c <= 0:
        return 1.0, 1.0, 0.0, out, math.inf
    return c, 1.0, float(sol[1]) / c, out, rss


def fit_fsr(sensor: str, circuit: SensorParams, fit_adc: ArrayLike, fit_force_n: ArrayLike,
            val_adc: ArrayLike, val_force_n: ArrayLike, model: FsrModel = "power_law"
            ) -> FsrCalibration:
    """Fit the FSR's conductance against force on loaded readings (the paper's 25-200 g
    weights), in the conductance domain the divider gives (not a polynomial in ADC counts)."""
    if model not in ("power_law", "linear_quadratic", "auto"):
        raise CalibrationError(f"model must be power_law, linear_quadratic or auto, "
                               f"got {model!r}")
    adc, force = _arr("fit_adc", fit_adc), _arr("fit_force_n", fit_force_n)
    vadc, vforce = _arr("val_adc", val_adc), _arr("val_force_n", val_force_n)
    _same_len(fit_adc=adc, fit_force_n=force)
    _same_len(val_adc=vadc, val_force_n=vforce)
    full = adc_full_scale(circuit)
    if len(vadc) < 1:
        raise CalibrationError("the validation set is empty")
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
    g = fsr_conductance(adc, circuit)
    fits = {}
    if model in ("power_law", "auto"):
        fits["power_law"] = _fit_fsr_power_law(force, g)
    if model in ("linear_quadratic", "auto"):
        fits["linear_quadratic"] = _fit_fsr_linear_quadratic(force, g)
    chosen = min(fits, key=lambda m: fits[m][4])
    c, n, k, out, rss = fits[chosen]
    if not math.isfinite(rss) or n <= 0:
        raise CalibrationError("FSR reading does not rise with force: check the sensor")
    cal = FsrCalibration(sensor, c, n, circuit, FitQuality(0.0, 0.0, 0, 0, (), "N"), chosen, k)
    if chosen == "linear_quadratic" and 1.0 + 2.0 * k * circuit.fsr_force_max_n <= 0:
        raise CalibrationError(f"the fitted FSR curve turns over below "
                               f"{circuit.fsr_force_max_n} N: check the weights and sensor")
    pred = cal.force_n(vadc)
    q = FitQuality(mape_pct(pred, vforce), float(np.max(np.abs(pred - vforce))),
                   int(np.count_nonzero(~out)), len(vadc),
                   tuple(int(i) for i in np.flatnonzero(out)), "N at the fingertip")
    return FsrCalibration(sensor, c, n, circuit, q, chosen, k)
