"""Hand-stiffness identification, the fit: the patient's passive joint stiffness and damping
from slow position sweeps of the relaxed hand in the glove (issue 19).

The model, per digit, from virtual work through the RCHM linkage (`glove.kinematics`: the
coupled MCP/PIP/DIP angles θ_j(x) of stroke x and their Jacobian J_j = dθ_j/dx): the nut
force F times the stroke speed v equals the sum of joint torque times joint speed, so with
passive joints τ_j = k_j (θ_j - r_j) + c θ̇_j (k_j the stiffness of joint group j, pulling
toward its rest r_j, c the joint damping, as `sim.model.PatientProfile` has them; the rest is
given, `finger_rest_rad`, 0 by default)

    F(x, v) = Σ_j k_j (θ_j(x) - r_j) J_j(x) + c Σ_j J_j(x)² v + f_glove

where f_glove is the glove's own force while closing (lead-screw and gear friction, the
current sense's offset: a constant per actuator, fitted, never assumed). What the host sees
of F is the firmware's estimate from the motor current through its current-force table,
after the 2 Hz Butterworth filter (`SensorParams`); the regressors are passed through the
same filter (at the firmware's 100 Hz), so the filter's 0.26 s lag is modelled, not
mistaken for negative damping.

Only closing strokes are fitted. While opening, the nut moves back against the motor's
back-EMF and the drive's duty is negative while its current still holds the finger, and the
firmware gives its force estimate the duty's sign: opening samples are recorded (and
plotted) but carry no trustworthy force sign. Closing at two speeds separates the damping
(which scales with v) from the glove's friction (which does not, once moving). A closing
stroke is fitted from where its nut breaks away (`BREAKAWAY_MM`): on a self-locking drive
(the real gear's) the screw, not the motor, holds the hand until then.

Two models: "proportional" (one scale per digit on a reference profile, PIP and DIP in the
proportion `REFERENCE_STIFFNESS` has them), and "separate" (MCP, PIP and DIP stiffness
free, pooled over the digits, whose different linkages give the joints different shapes).
Near full extension every θ_j J_j is close to linear in x, so a stiff hand, swept over a
millimetre or two, cannot tell the joints apart. The proportion is tested, not assumed: a
Wald test of the separate model's MCP, PIP and DIP, fitted on the fingers alone, against the
reference proportion (with that fit's full covariance; the thumb has no PIP, and its
unmodelled weight, below, biases its joints: NOTE: with the thumb in the test, the flaccid
hand's sweeps under POSITION's current limit rejected a proportion that was the truth, p 0.03,
and its separate-model DIP was 48 % low); where the data reject it (p < `PROPORTION_ALPHA`) the
separate model, with its wider intervals, is the hand's estimate, otherwise the
proportional one (NOTE: choosing the separate model only when its intervals were narrow,
an MCP-heavy hand, MCP 0.15, PIP 0.03, DIP 0.015, got the proportional model's MCP 0.073
with an interval of ±6 %: half the truth, the interval far from it).
Intervals are 95 % normal intervals from a heteroscedasticity and autocorrelation
consistent (Newey-West) covariance: the 10 Hz samples of a 2 Hz-filtered signal are far
from independent, and ordinary least-squares errors would be several times too narrow. To
that the uncertainty of the force estimate's own scale is added (`force_scale_rel_sd`: each
actuator's current-force table may be off by a few per cent, which moves its digit's
estimate by as much): with it the intervals cover what the glove cannot know, without it
only the scatter.

What the model leaves out, and where it shows: the weight of the phalanges. In the
handshake pose gravity acts along the fingers' flexion axes, but not along the thumb's once
its CMC has opened; on the emulator's flaccid hand (MCP 0.03 N·m/rad) that reads as a
thumb about 13 % less stiff than it is (in process, with gravity off, the thumb's force
slope matches the model within 0.1 %); on a stiff hand it is lost in the stiffness. The
glove's friction is fitted as f tanh(v / v_s), v_s one per glove from a grid
(`FRICTION_SPEEDS_MM_S`), because a stiff digit, pressed against the hand, creeps toward its
position command slower than the friction's saturation speed.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from scipy import signal, stats

from glove.kinematics import forward, joint_rates
from glove.params import DIGITS, GloveParams

JOINTS: tuple[str, ...] = ("mcp", "pip", "dip")
REFERENCE_STIFFNESS: tuple[float, float, float] = (0.03, 0.02, 0.01)
"""N·m/rad, MCP, PIP, DIP: the proportion of the proportional model, as
`sim.model.PatientProfile`'s defaults have it (a test keeps the two equal)."""
PROFILE_FIELDS: dict[str, str] = {
    "mcp": "mcp_stiffness_nm_per_rad", "pip": "pip_stiffness_nm_per_rad",
    "dip": "dip_stiffness_nm_per_rad", "damping": "joint_damping_nms_per_rad"}
REST_FIELDS: tuple[str, str] = ("finger_mcp_rest_rad", "finger_ip_rest_rad")
"""PatientProfile's rest angles, in `finger_rest_rad`'s order: given to the fit, not fitted."""
REST_MAX_RAD = math.pi / 2
"""The most a finger joint's rest may be flexed (rad), as `sim.model.REST_MAX_RAD` (a test
keeps the two equal: glove imports nothing of sim)."""
CONFIDENCE = 0.95
MISFIT_RATIO = 3.0
MISFIT_FLOOR_N = 0.1
"""A digit whose fit leaves more than MISFIT_RATIO times its held-still force noise, and at
least MISFIT_FLOOR_N, is flagged: its force does not follow a passive hand (an object or a
hard stop in its way, a patient who helped or resisted). On the emulator, sweeps of an
empty hand leave 0.03-0.06 N rms (flaccid to stiff, MCP-heavy); with the glue jar left in
a flaccid hand the digits pressing it left 0.09-0.32 N (NOTE: with the floor at 0.03 N and
4x the noise, which pressing the jar raises to 0.07-0.16 N, one such run got no warning and
a separate-model MCP 40 % high)."""
PROPORTION_ALPHA = 0.05
"""The reference proportion is rejected (and the separate model reported) below this p."""
HAC_LAG_S = 1.5
"""Newey-West lag: the filter's memory and the position loop's wander (samples further apart
than this are treated as independent)."""
SETTLE_S = 0.3
"""Samples this soon after a ramp (from its nut's breakaway) or a hold starts are left out:
the position loop's start-up (the nut's reflected inertia, the 1000:1 gear, is in the model
as a fitted term)."""
BREAKAWAY_MM = 0.01
"""A closing stroke starts where its nut has moved more than this forward (more than three
encoder counts, 0.003 mm each on the emulated glove): a self-locking drive's screw holds a
loaded nut until the motor pushes more than the hand does, and until then the motor's current
is a locked rotor's, rising from the near 0 N it read while the screw carried the hand open,
not the hand's force. NOTE: on the emulator's stiff hand with the self-locking drive the nut
stood still for the first 0.35 s of each slow closing ramp; fitted as the hand's force, that
left 0.18 N rms on the middle finger (a misfit warning)."""
STATUSES = ("identified", "failed", "cancelled")


@dataclass(frozen=True)
class Estimate:
    value: float
    lo: float
    hi: float
    unit: str

    @property
    def rel_half_width(self) -> float:
        """Half the interval's width over the value (inf for a value of 0)."""
        return (self.hi - self.lo) / 2 / abs(self.value) if self.value else math.inf

    def contains(self, x: float) -> bool:
        return self.lo <= x <= self.hi


@dataclass(frozen=True)
class SweepSegment:
    """One stretch of a digit's sweep: a closing or opening ramp at one speed, or a hold."""

    digit: str
    kind: str                  # "close", "open", "hold"
    speed_mm_s: float          # commanded (0 for a hold)
    start: int                 # sample indices [start, stop) into HandSweepRecord
    stop: int


@dataclass(frozen=True)
class HandSweepRecord:
    """The samples of one hand sweep (every telemetry period, all digits at once)."""

    digits: tuple[str, ...]
    time_s: tuple[float, ...]                       # firmware clock
    stroke_m: dict[str, tuple[float, ...]]
    speed_m_s: dict[str, tuple[float, ...]]
    force_n: dict[str, tuple[float, ...]]           # the firmware's estimate
    command_m: dict[str, tuple[float, ...]]
    segments: tuple[SweepSegment, ...]
    reach_m: dict[str, float]                       # where each digit's probe stopped
    reach_limited_by: dict[str, str]                # "force cap" or "stroke range"


@dataclass(frozen=True)
class DigitFit:
    """One digit's proportional fit: its joints' stiffness as one scale on the reference."""

    digit: str
    stiffness: dict[str, Estimate]                  # mcp, pip, dip (thumb: pip 0)
    scale: Estimate                                 # on REFERENCE_STIFFNESS
    damping: Estimate
    glove_force: Estimate                           # the glove's own closing force (N)
    reach_mm: float
    reach_limited_by: str
    n_samples: int
    rms_residual_n: float
    noise_rms_n: float                              # force scatter while held still
    stiffness_force_span_n: float                   # largest hand force in the sweep
    plot_stroke_mm: tuple[float, ...]
    plot_measured_n: tuple[float, ...]
    plot_fitted_n: tuple[float, ...]


@dataclass(frozen=True)
class HandIdentification:
    """The result of a hand-stiffness identification, ready to store (to_dict / from_dict).

    status "identified": `hand` holds the estimate (PatientProfile's joint groups and
    damping) from `model`; "failed" or "cancelled": `reason` (and `faults`, the glove's
    fault bits) say why, and whatever had been measured is not fitted."""

    status: str
    reason: str = ""
    faults: int = 0
    model: str = ""                                 # "proportional" or "separate"
    hand: dict[str, Estimate] = field(default_factory=dict)
    proportional: dict[str, Estimate] = field(default_factory=dict)
    separate: dict[str, Estimate] = field(default_factory=dict)
    digits: tuple[DigitFit, ...] = ()
    reference_stiffness: tuple[float, float, float] = REFERENCE_STIFFNESS
    force_table: str = ""                           # which current-force table the glove used
    force_scale_rel_sd: float = 0.0                 # its scale uncertainty, in the intervals
    glove_friction_speed_mm_s: float = 0.0          # v_s of the glove's friction f tanh(v/v_s)
    proportion_p_value: float = 1.0                 # Wald test of the reference proportion
    finger_rest_rad: tuple[float, float] = (0.0, 0.0)   # given: MCP; PIP and DIP (rad)
    warnings: tuple[str, ...] = ()                  # for the therapist: digits that misfit
    confidence: float = CONFIDENCE
    version: int = 1

    def __post_init__(self) -> None:
        if self.status not in STATUSES:
            raise ValueError(f"status must be one of {', '.join(STATUSES)}, got "
                             f"{self.status!r}")

    def profile_fields(self) -> dict[str, float]:
        """The estimate as PatientProfile's fields (for `sim.model.PatientProfile(**...)`)."""
        if self.status != "identified":
            raise ValueError(f"no estimate: the identification {self.status} ({self.reason})")
        out = {PROFILE_FIELDS[k]: max(0.0, e.value) for k, e in self.hand.items()}
        return out | dict(zip(REST_FIELDS, self.finger_rest_rad, strict=True))

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["reference_stiffness"] = list(self.reference_stiffness)
        d["finger_rest_rad"] = list(self.finger_rest_rad)
        return _finite(d)

    @staticmethod
    def from_dict(d: dict[str, Any]) -> HandIdentification:
        def ests(x: dict[str, Any]) -> dict[str, Estimate]:
            return {k: Estimate(**v) for k, v in x.items()}

        digits = tuple(DigitFit(**{**g, "stiffness": ests(g["stiffness"]),
                                   "scale": Estimate(**g["scale"]),
                                   "damping": Estimate(**g["damping"]),
                                   "glove_force": Estimate(**g["glove_force"]),
                                   **{k: tuple(g[k]) for k in ("plot_stroke_mm",
                                                               "plot_measured_n",
                                                               "plot_fitted_n")}})
                       for g in d.get("digits", ()))
        ref = tuple(float(v) for v in d["reference_stiffness"])
        return HandIdentification(
            status=d["status"], reason=d.get("reason", ""), faults=int(d.get("faults", 0)),
            model=d.get("model", ""), hand=ests(d.get("hand", {})),
            proportional=ests(d.get("proportional", {})),
            separate=ests(d.get("separate", {})), digits=digits,
            reference_stiffness=(ref[0], ref[1], ref[2]),
            force_table=d.get("force_table", ""),
            force_scale_rel_sd=float(d.get("force_scale_rel_sd", 0.0)),
            glove_friction_speed_mm_s=float(d.get("glove_friction_speed_mm_s", 0.0)),
            proportion_p_value=float(d.get("proportion_p_value", 1.0)),
            # One stored before the rest angle was given fitted about 0 rad.
            finger_rest_rad=check_finger_rest(d.get("finger_rest_rad", (0.0, 0.0))),
            warnings=tuple(d.get("warnings", ())),
            confidence=float(d["confidence"]),
            version=int(d["version"]))

    def summary(self) -> str:
        if self.status != "identified":
            return f"hand identification {self.status}: {self.reason}"
        parts = [f"{k} {e.value:.4g} [{e.lo:.4g}, {e.hi:.4g}] {e.unit}"
                 for k, e in self.hand.items()]
        return f"hand ({self.model} model): " + "; ".join(parts) + "".join(
            f". Note: {w}" for w in self.warnings)


def check_finger_rest(rest_rad: Any) -> tuple[float, float]:
    """The fingers' rest angles (MCP; PIP and DIP) as two floats in [0, REST_MAX_RAD];
    ValueError naming the angle otherwise."""
    try:
        pair = tuple(float(v) for v in rest_rad)
    except (TypeError, ValueError) as exc:
        raise ValueError(f"finger_rest_rad must be two angles in rad, got {rest_rad!r}"
                         ) from exc
    if len(pair) != 2:
        raise ValueError(f"finger_rest_rad must be two angles (MCP; PIP and DIP), got "
                         f"{len(pair)}")
    for name, v in zip(REST_FIELDS, pair, strict=True):
        if not (math.isfinite(v) and 0 <= v <= REST_MAX_RAD):
            raise ValueError(f"{name} must be in [0, {REST_MAX_RAD:.4g}] rad, got {v}")
    return pair[0], pair[1]


def _finite(x: Any) -> Any:
    """x with every float checked finite (a stored result never carries NaN)."""
    if isinstance(x, dict):
        return {k: _finite(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_finite(v) for v in x]
    if isinstance(x, float) and not math.isfinite(x):
        raise ValueError(f"a hand identification value is not finite: {x}")
    return x


# --- regressors ---------------------------------------------------------------------------

def joint_rest(digit: str, finger_rest_rad: tuple[float, float]) -> np.ndarray:
    """(3,) where the digit's MCP, PIP and DIP springs rest (rad): the fingers' at the
    patient's rest angles (MCP; PIP and DIP), the thumb's at 0 (`sim.model.PatientProfile`)."""
    if digit == "thumb":
        return np.zeros(3)
    mcp, ip = finger_rest_rad
    return np.array([mcp, ip, ip])


def joint_regressors(params: GloveParams, digit: str, stroke_m: np.ndarray,
                     rest_rad: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(N, 3) (θ_j - rest_j) J_j (N of nut force per N·m/rad of joint j's stiffness) and (N,)
    Σ_j J_j² (N per m/s of stroke speed, per N·m·s/rad of joint damping) at strokes in m;
    rest_rad (MCP, PIP, DIP) as `joint_rest` gives it, None for 0."""
    link = params.digit(digit)
    x_mm = np.clip(np.asarray(stroke_m, dtype=float) * 1e3, 0.0, None)
    pose = forward(link, params.joint_limits, x_mm, strict=False)
    j = joint_rates(link, pose) * 1e3                   # rad/m
    theta = np.stack([pose.mcp_rad, pose.pip_rad, pose.dip_rad], axis=-1)
    if rest_rad is not None:
        theta = theta - rest_rad
    return theta * j, np.sum(j * j, axis=-1)


def firmware_filter(params: GloveParams) -> np.ndarray:
    """The firmware's current filter as second-order sections (as control.hpp builds it)."""
    s = params.sensors
    return signal.butter(s.current_filter_order, s.current_filter_cutoff_hz,
                         fs=s.current_loop_hz, output="sos")


FRICTION_SPEEDS_MM_S: tuple[float, ...] = (0.05, 0.1, 0.15, 0.2, 0.3, 0.4, 0.5, 0.7, 1.0,
                                            1.5)
"""Candidate speeds at which the glove's friction reaches its full value (the glove's
friction f tanh(v / v_s)); the one whose pooled fit leaves the least residual is taken."""


@dataclass(frozen=True)
class _Grid:
    """A digit's sweep on the firmware's control grid: the raw (unfiltered) regressors."""

    time_s: np.ndarray          # grid
    raw: np.ndarray             # (M, 4): θJ for MCP, PIP, DIP; Σ J² v
    speed_m_s: np.ndarray       # stroke speed on the grid
    accel_m_s2: np.ndarray
    closing: np.ndarray         # (M,) 1 in closing segments


def _grid(params: GloveParams, digit: str, time_s: np.ndarray, stroke_m: np.ndarray,
          closing: np.ndarray, rest_rad: np.ndarray) -> _Grid:
    rate = params.sensors.current_loop_hz
    t0, t1 = float(time_s[0]), float(time_s[-1])
    grid = t0 + np.arange(int(math.floor((t1 - t0) * rate)) + 1) / rate
    x = np.interp(grid, time_s, stroke_m)
    v = np.gradient(x, 1.0 / rate) if len(x) > 1 else np.zeros_like(x)
    acc = np.gradient(v, 1.0 / rate) if len(x) > 1 else np.zeros_like(x)
    phi, psi = joint_regressors(params, digit, x, rest_rad)
    ind = np.interp(grid, time_s, closing.astype(float)) > 0.5
    return _Grid(grid, np.column_stack([phi, psi * v]), v, acc, ind.astype(float))


def filtered_design(params: GloveParams, g: _Grid, time_s: np.ndarray,
                    friction_speed_m_s: float) -> np.ndarray:
    """(N, 6) regressors at the sample times, through the firmware's filter (from rest: the
    sweep starts at rest, fingers open): θJ for MCP, PIP, DIP, the damping term Σ J² v, the
    glove's friction while closing tanh(v / v_s), and the stroke acceleration (the glove's
    reflected inertia, kg)."""
    fric = g.closing * np.tanh(np.maximum(g.speed_m_s, 0.0) / friction_speed_m_s)
    raw = np.column_stack([g.raw, fric, g.accel_m_s2])
    filt = signal.sosfilt(firmware_filter(params), raw, axis=0)
    return np.column_stack([np.interp(time_s, g.time_s, filt[:, k])
                            for k in range(raw.shape[1])])


# --- least squares with a HAC covariance --------------------------------------------------

def hac_lstsq(a: np.ndarray, y: np.ndarray, groups: np.ndarray, lag: int
              ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Least squares with a Newey-West covariance; residuals in different `groups` (separate
    ramps) are taken as independent. Returns (coef, cov, residuals)."""
    coef, *_ = np.linalg.lstsq(a, y, rcond=None)
    r = y - a @ coef
    bread = np.linalg.pinv(a.T @ a)
    meat = np.zeros((a.shape[1], a.shape[1]))
    for g in np.unique(groups):
        idx = np.flatnonzero(groups == g)
        u = a[idx] * r[idx, None]
        meat += u.T @ u
        for k in range(1, min(lag, len(idx) - 1) + 1):
            w = 1.0 - k / (lag + 1)
            gam = u[k:].T @ u[:-k]
            meat += w * (gam + gam.T)
    n, p = a.shape
    cov = bread @ meat @ bread * (n / max(n - p, 1))
    return coef, cov, r


def _est(value: float, se: float, unit: str) -> Estimate:
    z = float(stats.norm.ppf(0.5 + CONFIDENCE / 2))
    return Estimate(float(value), float(value - z * se), float(value + z * se), unit)


# --- the fit ------------------------------------------------------------------------------

@dataclass(frozen=True)
class _DigitData:
    digit: str
    design: np.ndarray          # (N, 6) filtered regressors of the fitted samples
    force: np.ndarray
    groups: np.ndarray          # ramp id of each sample
    stroke_m: np.ndarray


@dataclass(frozen=True)
class _DigitSweep:
    """One digit's samples and its grid, before a friction speed is chosen."""

    digit: str
    time_s: np.ndarray
    force: np.ndarray
    stroke_m: np.ndarray
    use: np.ndarray
    groups: np.ndarray
    grid: _Grid
    closings: int = 0
    unmoved: int = 0           # closings whose nut never broke away (left out)

    def data(self, params: GloveParams, friction_speed_m_s: float) -> _DigitData:
        design = filtered_design(params, self.grid, self.time_s, friction_speed_m_s)
        u = self.use
        return _DigitData(self.digit, design[u], self.force[u], self.groups[u],
                          self.stroke_m[u])


def _digit_sweep(params: GloveParams, rec: HandSweepRecord, digit: str,
                 finger_rest_rad: tuple[float, float] = (0.0, 0.0)) -> _DigitSweep:
    t = np.asarray(rec.time_s)
    x = np.asarray(rec.stroke_m[digit])
    f = np.asarray(rec.force_n[digit])
    closing = np.zeros(len(t), dtype=bool)
    use = np.zeros(len(t), dtype=bool)
    groups = np.full(len(t), -1)
    closings = unmoved = 0
    for k, seg in enumerate(rec.segments):
        if seg.digit != digit or seg.kind != "close" or seg.stop <= seg.start:
            continue
        closings += 1
        moved = np.flatnonzero(x[seg.start:seg.stop] > x[seg.start] + BREAKAWAY_MM * 1e-3)
        if not len(moved):
            unmoved += 1                    # the nut never broke away: nothing to fit
            continue
        start = seg.start + max(0, int(moved[0]) - 1)
        closing[start:seg.stop] = True
        keep = np.arange(start, seg.stop)
        keep = keep[t[keep] >= t[start] + SETTLE_S]
        use[keep] = True
        groups[keep] = k
    grid = _grid(params, digit, t, x, closing, joint_rest(digit, finger_rest_rad))
    return _DigitSweep(digit, t, f, x, use, groups, grid, closings, unmoved)


def _noise_rms(rec: HandSweepRecord, digit: str) -> float:
    """Force scatter while the digit is held still (holds after the filter has settled)."""
    t = np.asarray(rec.time_s)
    f = np.asarray(rec.force_n[digit])
    devs: list[np.ndarray] = []
    for seg in rec.segments:
        if seg.digit == digit and seg.kind == "hold":
            idx = np.arange(seg.start, seg.stop)
            idx = idx[t[idx] >= t[seg.start] + SETTLE_S]
            if len(idx) >= 3:
                y = f[idx]
                # Detrended: the hold's force still relaxes a little with the filter.
                devs.append(y - np.polyval(np.polyfit(np.arange(len(y)), y, 1),
                                           np.arange(len(y))))
    return float(np.sqrt(np.mean(np.concatenate(devs) ** 2))) if devs else 0.0


def _lag_samples(rec: HandSweepRecord) -> int:
    t = np.asarray(rec.time_s)
    dt = float(np.median(np.diff(t))) if len(t) > 1 else 0.1
    return max(1, int(round(HAC_LAG_S / dt)))


def fit_digit(params: GloveParams, rec: HandSweepRecord, digit: str,
              reference: tuple[float, float, float] = REFERENCE_STIFFNESS,
              friction_speed_m_s: float = 0.4e-3, sweep: _DigitSweep | None = None,
              force_scale_rel_sd: float = 0.0) -> DigitFit:
    """The proportional fit of one digit: F = s Σ_j k_ref,j θ_j J_j + c Σ J² v
    + f tanh(v / v_s) + m a."""
    sw = sweep or _digit_sweep(params, rec, digit)
    if sw.closings and sw.unmoved == sw.closings:
        raise ValueError(f"{digit}'s nut did not move in any of its {sw.closings} closing "
                         "sweeps: a jam, or a digit too stiff for POSITION's current limit")
    d = sw.data(params, friction_speed_m_s)
    if len(d.force) < 10:
        raise ValueError(f"{digit}: only {len(d.force)} closing samples to fit (at least 10)")
    ref = np.asarray(reference)
    a = np.column_stack([d.design[:, :3] @ ref, d.design[:, 3], d.design[:, 4],
                         d.design[:, 5]])
    coef, cov, r = hac_lstsq(a, d.force, d.groups, _lag_samples(rec))
    cov = cov + scale_covariance(a, d.force - r, np.zeros(len(r)), force_scale_rel_sd)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    scale = _est(coef[0], se[0], "× reference")
    stiff = {j: _est(coef[0] * ref[i], se[0] * ref[i], "N·m/rad")
             for i, j in enumerate(JOINTS)}
    fitted = a @ coef
    n_plot = max(1, len(fitted) // 120)
    span = float(np.max(np.abs(d.design[:, :3] @ (ref * coef[0])))) if len(fitted) else 0.0
    return DigitFit(
        digit=digit, stiffness=stiff, scale=scale,
        damping=_est(coef[1], se[1], "N·m·s/rad"),
        glove_force=_est(coef[2], se[2], "N"),
        reach_mm=rec.reach_m[digit] * 1e3, reach_limited_by=rec.reach_limited_by[digit],
        n_samples=len(d.force), rms_residual_n=float(np.sqrt(np.mean(r * r))),
        noise_rms_n=_noise_rms(rec, digit), stiffness_force_span_n=span,
        plot_stroke_mm=tuple(float(v) for v in d.stroke_m[::n_plot] * 1e3),
        plot_measured_n=tuple(float(v) for v in d.force[::n_plot]),
        plot_fitted_n=tuple(float(v) for v in fitted[::n_plot]))


def scale_covariance(a: np.ndarray, fitted: np.ndarray, owner: np.ndarray,
                     rel_sd: float) -> np.ndarray:
    """The coefficients' covariance from each actuator's force estimate being off by an
    unknown scale (independent, relative sd `rel_sd`): a scale δ on actuator d's forces moves
    the coefficients by δ (A'A)⁻¹ A_d' y_d."""
    bread = np.linalg.pinv(a.T @ a)
    cov = np.zeros((a.shape[1], a.shape[1]))
    for d in np.unique(owner):
        idx = owner == d
        b = bread @ (a[idx].T @ fitted[idx])
        cov += rel_sd * rel_sd * np.outer(b, b)
    return cov


def proportion_p_value(coef: np.ndarray, cov: np.ndarray,
                       reference: tuple[float, float, float]) -> float:
    """p of the Wald test that (k_mcp, k_pip, k_dip) = coef lie in `reference`'s proportion
    (k_pip = r_p k_mcp, k_dip = r_d k_mcp), with their covariance `cov` (3 x 3)."""
    r = np.array([[-reference[1] / reference[0], 1.0, 0.0],
                  [-reference[2] / reference[0], 0.0, 1.0]])
    g = r @ coef
    w = float(g @ np.linalg.pinv(r @ cov @ r.T) @ g)
    return float(stats.chi2.sf(w, df=2))


def _pooled(params: GloveParams, rec: HandSweepRecord, data: list[_DigitData],
            reference: tuple[float, float, float] | None, force_scale_rel_sd: float
            ) -> tuple[dict[str, Estimate], np.ndarray, np.ndarray]:
    """One fit over every digit: shared stiffness (one scale on `reference`, or MCP, PIP, DIP
    free with reference None) and damping; each actuator its own glove force and inertia."""
    n_dig = len(data)
    blocks, ys, gs = [], [], []
    for i, d in enumerate(data):
        stiff = d.design[:, :3] if reference is None else (d.design[:, :3] @ np.asarray(
            reference))[:, None]
        own = np.zeros((len(d.force), 2 * n_dig))
        own[:, i] = d.design[:, 4]
        own[:, n_dig + i] = d.design[:, 5]
        blocks.append(np.column_stack([stiff, d.design[:, 3], own]))
        ys.append(d.force)
        gs.append(d.groups + 1000 * i)
    a, y, g = np.vstack(blocks), np.concatenate(ys), np.concatenate(gs)
    if reference is None and not any(d.digit != "thumb" for d in data):
        a = np.delete(a, 1, axis=1)  # the thumb alone has no PIP
    coef, cov, r = hac_lstsq(a, y, g, _lag_samples(rec))
    owner = np.concatenate([np.full(len(d.force), i) for i, d in enumerate(data)])
    cov = cov + scale_covariance(a, y - r, owner, force_scale_rel_sd)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    out: dict[str, Estimate] = {}
    if reference is None:
        names = list(JOINTS) if a.shape[1] == 3 + 1 + 2 * n_dig else ["mcp", "dip"]
        for i, j in enumerate(names):
            out[j] = _est(coef[i], se[i], "N·m/rad")
        k = len(names)
    else:
        for i, j in enumerate(JOINTS):
            out[j] = _est(coef[0] * reference[i], se[0] * reference[i], "N·m/rad")
        k = 1
    out["damping"] = _est(coef[k], se[k], "N·m·s/rad")
    return out, coef[:k], cov[:k, :k]


def _pooled_residual(params: GloveParams, sweeps: list[_DigitSweep], v_s: float,
                     reference: tuple[float, float, float]) -> float:
    total = 0.0
    for sw in sweeps:
        d = sw.data(params, v_s)
        a = np.column_stack([d.design[:, :3] @ np.asarray(reference), d.design[:, 3:]])
        coef, *_ = np.linalg.lstsq(a, d.force, rcond=None)
        total += float(np.sum((d.force - a @ coef) ** 2))
    return total


ESTIMATE_WORDS = {"mcp": "MCP stiffness", "pip": "PIP stiffness", "dip": "DIP stiffness",
                  "damping": "damping"}


def fit_hand(params: GloveParams, rec: HandSweepRecord, force_table: str = "",
             reference: tuple[float, float, float] = REFERENCE_STIFFNESS,
             force_scale_rel_sd: float = 0.0,
             finger_rest_rad: tuple[float, float] = (0.0, 0.0)) -> HandIdentification:
    """Every digit's fit and the hand's estimate (see the module docstring). The glove's
    friction speed v_s is one for the glove (its lead screws are alike): the candidate
    leaving the least residual over every digit.

    force_scale_rel_sd: how far (relative, 1 sd) each actuator's force estimate may be off in
    scale (its current-force table: a calibration's error, or the spread of glove units for
    an uncalibrated one); it widens every interval, per digit and pooled, as it would move
    the estimate. 0: the intervals cover the measurement's scatter only.

    finger_rest_rad: where the four fingers' MCP and their PIP and DIP rest (rad, the
    therapist's goniometer on the relaxed hand; the thumb's rest at 0): the springs are
    fitted about it, k (θ - θ_rest). It is given, not fitted."""
    if not (math.isfinite(force_scale_rel_sd) and 0 <= force_scale_rel_sd < 1):
        raise ValueError(f"force_scale_rel_sd must be in [0, 1), got {force_scale_rel_sd}")
    rest = check_finger_rest(finger_rest_rad)
    sweeps = [_digit_sweep(params, rec, dg, rest) for dg in rec.digits]
    v_s = min((v * 1e-3 for v in FRICTION_SPEEDS_MM_S),
              key=lambda v: _pooled_residual(params, sweeps, v, reference))
    digits = tuple(fit_digit(params, rec, sw.digit, reference, v_s, sw, force_scale_rel_sd)
                   for sw in sweeps)
    data = [sw.data(params, v_s) for sw in sweeps]
    prop, _, _ = _pooled(params, rec, data, reference, force_scale_rel_sd)
    sep, coef, cov = _pooled(params, rec, data, None, force_scale_rel_sd)
    # The proportion is tested on the fingers alone: the thumb has no PIP, and its weight,
    # which the model leaves out, biases its joints' stiffness (see the module docstring).
    fingers = [d for d in data if d.digit != "thumb"]
    p_value = 1.0
    if fingers:
        _, f_coef, f_cov = _pooled(params, rec, fingers, None, force_scale_rel_sd)
        p_value = proportion_p_value(f_coef, f_cov, reference)
    warnings = tuple(
        f"{sw.digit}'s nut did not move in {sw.unmoved} of its {sw.closings} closing sweeps "
        "(left out of the fit): a jam, or a digit too stiff for POSITION's current limit?"
        for sw in sweeps if sw.unmoved)
    warnings += tuple(
        f"{g.digit}'s force departs from a passive hand's (fit residual {g.rms_residual_n:.3f}"
        f" N rms against {g.noise_rms_n:.3f} N of noise): an object or a hard stop in its "
        "way, or the patient helped or resisted?" for g in digits
        if g.rms_residual_n > max(MISFIT_FLOOR_N, MISFIT_RATIO * g.noise_rms_n))
    resolved = p_value < PROPORTION_ALPHA
    model = "separate" if resolved else "proportional"
    hand = sep if resolved else prop
    # Below zero beyond its interval: the data contradict a passive hand (within it, an
    # estimate near 0 is noise, and the profile takes it as 0 unremarked).
    warnings += tuple(
        f"the {ESTIMATE_WORDS[k]} came out below zero ({e.value:.3f} {e.unit}, all of its "
        f"interval), which no hand has; the hand takes it as 0" for k, e in hand.items()
        if e.hi < 0)
    return HandIdentification(status="identified", model=model,
                              hand=hand, proportional=prop, separate=sep,
                              digits=digits, reference_stiffness=reference,
                              force_table=force_table, force_scale_rel_sd=force_scale_rel_sd,
                              glove_friction_speed_mm_s=v_s * 1e3, proportion_p_value=p_value,
                              finger_rest_rad=rest, warnings=warnings)


__all__ = ["DIGITS", "Estimate", "DigitFit", "HandIdentification", "HandSweepRecord",
           "SweepSegment", "filtered_design", "fit_digit", "fit_hand", "joint_regressors"]
