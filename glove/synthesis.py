"""Kinematic synthesis (paper Sec. 2.3): fit each digit's design variables to grasp landmarks.

Objective (Eq. 10): Z = sum_k w_k . e_k, where e_k holds the absolute error (deg) of each of
the 15 joint angles at landmark k between the glove and the hand. The glove's actuator
positions at the landmarks are decision variables too (the optimizer chooses where along
its one-DOF path the glove best matches each posture). Constraints: Eqs. 11-13 along the path
from extension to the last landmark, the rack constraints Eqs. 14-17, every chain assembled
and on its monotonic branch. Digits are independent (the objective is a sum and no constraint
couples two digits), so optimizing them one at a time equals optimizing them together.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import minimize

from glove.params import DIGITS, GloveParams, JointLimits, LinkageParams, design_fields

FloatArray = NDArray[np.float64]
N_JOINTS_PER_DIGIT = 3
JOINT_NAMES: tuple[str, ...] = tuple(
    f"{d}_{j}" for d in DIGITS for j in (("cmc", "mcp", "ip") if d == "thumb"
                                          else ("mcp", "pip", "dip")))
_SQRT_FLOOR = 1e-9
_EPS_DEG = 1e-6
FEASIBILITY_TOL = 1e-6
"""How far below zero a constraint margin (mm, rad or a unitless assembly ratio) may fall and
still count as held: SLSQP stops on an active constraint within its own tolerance, and
another machine's floating-point path moves that by far less than this."""


class LandmarkError(ValueError):
    """A landmark file is malformed."""


@dataclass(frozen=True)
class Landmarks:
    """K landmarks x 15 joint angles (rad) with their Eq. 10 weights."""

    angles_rad: FloatArray   # (K, 15) in JOINT_NAMES order
    weights: FloatArray      # (K, 15)
    name: str = "landmarks"
    source: tuple[str, ...] = ()

    def digit(self, digit: str) -> tuple[FloatArray, FloatArray]:
        """(K, 3) angles and weights for one digit (thumb: cmc, mcp, ip)."""
        i = DIGITS.index(digit) * N_JOINTS_PER_DIGIT
        return self.angles_rad[:, i:i + 3], self.weights[:, i:i + 3]


def load_landmarks(path: str | Path | None = None) -> Landmarks:
    """Load a landmark JSON file (the shipped natural-grasp set by default) and validate it."""
    if path is None:
        ref = resources.files("glove") / "data" / "landmarks_natural_grasp.json"
        text, where = ref.read_text(encoding="utf-8"), str(ref)
    else:
        p = Path(path)
        if not p.is_file():
            raise LandmarkError(f"{p}: landmark file not found")
        text, where = p.read_text(encoding="utf-8"), str(p)
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise LandmarkError(f"{where}: not valid JSON ({exc})") from exc
    if not isinstance(raw, dict):
        raise LandmarkError(f"{where}: expected a JSON object")
    joints = raw.get("joints", list(JOINT_NAMES))
    if list(joints) != list(JOINT_NAMES):
        raise LandmarkError(f"{where}: field 'joints' must list {', '.join(JOINT_NAMES)}")
    angles = _matrix(raw, "angles_deg", where)
    weights = _matrix(raw, "weights", where) if "weights" in raw else np.ones_like(angles)
    if weights.shape != angles.shape:
        raise LandmarkError(f"{where}: field 'weights' must have the shape of 'angles_deg' "
                            f"{angles.shape}, got {weights.shape}")
    if np.any(weights < 0):
        raise LandmarkError(f"{where}: field 'weights' must be >= 0")
    if np.any(angles < 0) or np.any(angles > 180):
        raise LandmarkError(f"{where}: field 'angles_deg' must lie in [0, 180] degrees")
    src = raw.get("source", ())
    return Landmarks(np.radians(angles), weights, str(raw.get("name", Path(where).stem)),
                     tuple(src) if isinstance(src, list) else (str(src),))


def _matrix(raw: dict, key: str, where: str) -> FloatArray:
    if key not in raw:
        raise LandmarkError(f"{where}: field '{key}' is missing (expected K rows of 15 numbers)")
    try:
        m = np.asarray(raw[key], dtype=float)
    except (TypeError, ValueError) as exc:
        raise LandmarkError(f"{where}: field '{key}' must hold only numbers") from exc
    if m.ndim != 2 or m.shape[1] != len(JOINT_NAMES) or m.shape[0] < 1:
        raise LandmarkError(f"{where}: field '{key}' must be K rows of {len(JOINT_NAMES)} "
                            f"numbers, got shape {m.shape}")
    if not np.all(np.isfinite(m)):
        raise LandmarkError(f"{where}: field '{key}' holds a non-finite number")
    return m


# --- soft (non-raising) chain evaluation for the optimizer ------------------------------

def _slider(h: float, l_: float, a: float, th: FloatArray) -> tuple[FloatArray, FloatArray]:
    phi = a + th
    margin = l_ * l_ - (h * (1.0 - np.sin(phi))) ** 2
    return h * np.cos(phi) - np.sqrt(np.maximum(margin, _SQRT_FLOOR)), margin / (l_ * l_)


def _disp(h: float, l_: float, a: float, th: FloatArray) -> tuple[FloatArray, FloatArray]:
    s0, m0 = _slider(h, l_, a, np.zeros(1))
    s, m = _slider(h, l_, a, th)
    return s0 - s, np.minimum(m, m0)


def _deriv(h: float, l_: float, a: float, th: FloatArray) -> FloatArray:
    phi = a + th
    margin = np.maximum(l_ * l_ - (h * (1.0 - np.sin(phi))) ** 2, _SQRT_FLOOR)
    return h * np.sin(phi) + h * h * (1.0 - np.sin(phi)) * np.cos(phi) / np.sqrt(margin)


def _inverse(h: float, l_: float, a: float, d: FloatArray) -> tuple[FloatArray, FloatArray]:
    s0, _ = _slider(h, l_, a, np.zeros(1))
    s = s0 - d
    ratio = 0.5 * (s * s + 2 * h * h - l_ * l_) / (h * np.sqrt(s * s + h * h))
    th = np.arctan2(h, s) - np.arccos(np.clip(ratio, -1.0, 1.0)) - a
    return th, 1.0 - np.abs(ratio)


@dataclass(frozen=True)
class _Eval:
    angles: FloatArray    # (N, 3) mcp, pip, dip (thumb: mcp, 0, ip)
    margins: FloatArray   # every inequality, >= 0 when satisfied
    names: tuple[str, ...]


def _evaluate(link: LinkageParams, limits: JointLimits, mcp: FloatArray) -> _Eval:
    """Coupled angles along MCP angles plus the signed margin of every constraint."""
    L = link
    parts: list[tuple[str, FloatArray]] = []
    _, m = _disp(L.h_mcp, L.l_mcp_1, L.alpha_mcp_1, mcp)
    parts.append(("assembly_mcp_1", m))
    parts.append(("monotonic_mcp_1", _deriv(L.h_mcp, L.l_mcp_1, L.alpha_mcp_1, mcp) / L.h_mcp))
    rack1, m = _disp(L.h_mcp, L.l_mcp_2, L.alpha_mcp_2, mcp)
    parts.append(("assembly_mcp_2", m))
    parts.append(("eq11_mcp", limits.mcp_rad[1] - mcp))
    if L.is_thumb:
        pip = np.zeros_like(mcp)
        dip, m = _inverse(L.h_dip, L.l_dip_1, L.alpha_dip_1, rack1)
        parts.append(("reach_dip_1", m))
        rack_max = float(np.max(rack1))
        parts.append(("eq14_rack", np.atleast_1d(
            L.l_p - L.h_mcp * math.cos(L.alpha_mcp_1) - L.h_dip * math.cos(L.alpha_dip_1)
            - 2.0 * rack_max)))
    else:
        assert L.h_pip and L.l_pip_1 and L.l_pip_2 and L.alpha_pip_1 and L.alpha_pip_2 and L.l_m
        pip, m = _inverse(L.h_pip, L.l_pip_1, L.alpha_pip_1, rack1)
        parts.append(("reach_pip_1", m))
        parts.append(("monotonic_pip_1", _deriv(L.h_pip, L.l_pip_1, L.alpha_pip_1, pip) / L.h_pip))
        rack2, m = _disp(L.h_pip, L.l_pip_2, L.alpha_pip_2, pip)
        parts.append(("assembly_pip_2", m))
        dip, m = _inverse(L.h_dip, L.l_dip_1, L.alpha_dip_1, rack2)
        parts.append(("reach_dip_1", m))
        parts.append(("eq12_pip", limits.pip_rad[1] - pip))
        parts.append(("eq12_pip_low", pip - limits.pip_rad[0]))
        parts.append(("eq14_rack", np.atleast_1d(
            L.l_p - L.h_mcp * math.cos(L.alpha_mcp_1) - L.h_pip * math.cos(L.alpha_pip_2)
            - 2.0 * float(np.max(rack1)))))
        # Eq. 15 names alpha_dip,2, which the DIP (driving chain only) does not have: read
        # it as the DIP's one crank angle.
        parts.append(("eq15_rack", np.atleast_1d(
            L.l_m - L.h_pip * math.cos(L.alpha_pip_1) - L.h_dip * math.cos(L.alpha_dip_1)
            - 2.0 * float(np.max(rack2)))))
        parts.append(("eq16_h", np.atleast_1d(L.h_mcp - L.h_pip)))
        parts.append(("eq17_h", np.atleast_1d(L.h_pip - L.h_dip)))
    parts.append(("monotonic_dip_1", _deriv(L.h_dip, L.l_dip_1, L.alpha_dip_1, dip) / L.h_dip))
    parts.append(("eq13_dip", limits.dip_rad[1] - dip))
    parts.append(("eq13_dip_low", dip - limits.dip_rad[0]))
    if L.is_thumb:
        parts.append(("eq17_h", np.atleast_1d(L.h_mcp - L.h_dip)))
    names = tuple(n for n, v in parts for _ in range(np.size(v)))
    margins = np.concatenate([np.atleast_1d(v) for _, v in parts])
    return _Eval(np.stack([mcp, pip, dip], axis=-1), margins, names)


# --- problem definition -------------------------------------------------------------------

@dataclass(frozen=True)
class SynthesisBounds:
    """Box bounds of the design variables (lengths mm, angles rad)."""

    connector_mm: tuple[float, float] = (5.0, 30.0)
    height_mm: tuple[float, float] = (8.0, 20.0)
    alpha_rad: tuple[float, float] = (math.radians(5.0), math.radians(60.0))

    def of(self, name: str) -> tuple[float, float]:
        if name.startswith("alpha"):
            return self.alpha_rad
        if name.startswith("h_"):
            return self.height_mm
        return self.connector_mm


@dataclass(frozen=True)
class SynthesisCfg:
    bounds: SynthesisBounds = field(default_factory=SynthesisBounds)
    path_samples: int = 16      # points from extension to the last landmark for Eqs. 11-13
    rack_constraints: bool = True
    """Enforce Eqs. 14-15. In the DESIGN.md reading of Eqs. 2-7 the paper's own Table 2
    breaks them already at small flexion (see `constraint_margins`), so a study may need
    them off; the result always says whether they hold."""
    max_iter: int = 300
    tol: float = 1e-9
    starts: int = 1
    """Local SLSQP runs per digit: from the given design, then from seeded perturbations of
    it (the problem has many local minima); the best feasible run wins. One start keeps a
    full synthesis inside its 30 s budget on two cores; more find better optima slower."""
    start_spread: float = 0.25
    seed: int = 0
    workers: int = 2
    """Processes for the (digit, start) runs; 1 runs them in this process."""
    check_samples: int = 64
    """Points along the path at which the result's constraints are checked
    (`constraint_margins`); denser than `path_samples`, so a violation between the
    optimizer's points shows."""


@dataclass(frozen=True)
class DigitSynthesis:
    digit: str
    link: LinkageParams
    landmark_strokes_mm: tuple[float, ...]
    joint_rmse_deg: tuple[float, float, float]   # thumb: (cmc, mcp, ip); cmc matched exactly
    objective: float                            # Eq. 10, weighted sum of absolute errors (deg)
    constraints_ok: bool                        # every enforced constraint holds
    violated: tuple[str, ...]                   # every constraint that fails, enforced or not
    worst_constraint: str
    worst_margin: float
    path_mcp_max_rad: float                     # the checked path: extension to this MCP angle
    iterations: int
    seconds: float


@dataclass(frozen=True)
class SynthesisResult:
    digits: dict[str, DigitSynthesis]
    landmarks: str
    seconds: float

    @property
    def objective(self) -> float:
        return float(sum(d.objective for d in self.digits.values()))

    @property
    def constraints_ok(self) -> bool:
        return all(d.constraints_ok for d in self.digits.values())

    def params(self, base: GloveParams) -> GloveParams:
        from dataclasses import replace
        return replace(base, digits={**base.digits, **{k: v.link for k, v in
                                                        self.digits.items()}})


def _glove_angles(link: LinkageParams, target: FloatArray) -> tuple[FloatArray, FloatArray]:
    """Which glove joints compare with which landmark columns: (glove idx, landmark idx)."""
    if link.is_thumb:
        return np.array([0, 2]), np.array([1, 2])   # glove mcp, ip  vs  landmark mcp, ip
    return np.array([0, 1, 2]), np.array([0, 1, 2])


def synthesize_digit(link: LinkageParams, limits: JointLimits, target_rad: FloatArray,
                     weights: FloatArray, cfg: SynthesisCfg | None = None) -> DigitSynthesis:
    """Optimize one digit's design variables (and its landmark actuator positions)."""
    cfg = cfg or SynthesisCfg()
    t0 = time.perf_counter()
    names = design_fields(link)
    gi, li = _glove_angles(link, target_rad)
    tgt = target_rad[:, li]
    w = weights[:, li]
    k = tgt.shape[0]
    x0 = np.array([getattr(link, n) for n in names] + list(np.clip(
        tgt[:, 0], 1e-3, limits.mcp_rad[1] - 1e-3)))
    bounds = [cfg.bounds.of(n) for n in names] + [(0.0, limits.mcp_rad[1])] * k
    lo = np.array([b[0] for b in bounds])
    span = np.array([b[1] for b in bounds]) - lo
    # SLSQP works in unit-scaled variables: lengths (mm) and angles (rad) differ in scale.
    u0 = np.clip((x0 - lo) / span, 0.0, 1.0)
    nd = len(names)

    def unpack(u: FloatArray) -> tuple[LinkageParams, FloatArray]:
        x = lo + u * span
        return link.with_design(**{n: float(v) for n, v in zip(names, x[:nd], strict=True)}), x[nd:]

    def path(lk: LinkageParams, mcp_k: FloatArray) -> FloatArray:
        top = float(np.max(mcp_k))
        # The path starts one step past extension: at theta = 0 every angle is 0 whatever
        # the design, and those constant constraints only degrade SLSQP's subproblem.
        return np.concatenate([np.linspace(0.0, top, cfg.path_samples + 1)[1:], mcp_k])

    def errors_deg(x: FloatArray) -> FloatArray:
        lk, mcp_k = unpack(x)
        ev = _evaluate(lk, limits, mcp_k)
        return np.degrees(ev.angles[:, gi] - tgt)

    def objective(x: FloatArray) -> float:
        e = errors_deg(x)
        return float(np.sum(w * np.sqrt(e * e + _EPS_DEG**2)))

    def constraints(x: FloatArray) -> FloatArray:
        lk, mcp_k = unpack(x)
        ev = _evaluate(lk, limits, path(lk, mcp_k))
        return ev.margins if cfg.rack_constraints else ev.margins[keep]

    probe = _evaluate(link, limits, np.linspace(0.1, 0.2, cfg.path_samples + k))
    keep = np.array([not n.startswith(("eq14", "eq15")) for n in probe.names])

    res = minimize(objective, u0, method="SLSQP", bounds=[(0.0, 1.0)] * len(u0),
                   constraints=[{"type": "ineq", "fun": constraints}],
                   options={"maxiter": cfg.max_iter, "ftol": cfg.tol})
    x = res.x
    lk, mcp_k = unpack(x)
    top = float(np.max(mcp_k))
    # The flag, the violations and the worst margin come from the same evaluation a user can
    # repeat (`constraint_margins` along the recorded path), not from the optimizer's samples.
    margins = constraint_margins(lk, limits, top, cfg.check_samples)
    enforced = {n: cfg.rack_constraints or not n.startswith(("eq14", "eq15")) for n in margins}
    worst = min(margins, key=margins.__getitem__)  # over every constraint, enforced or not
    e = errors_deg(x)
    rmse = np.sqrt(np.mean(e * e, axis=0))
    joint_rmse = (0.0, float(rmse[0]), float(rmse[1])) if link.is_thumb else tuple(
        float(v) for v in rmse)
    strokes = _disp(lk.h_mcp, lk.l_mcp_1, lk.alpha_mcp_1, mcp_k)[0]
    return DigitSynthesis(
        digit=link.digit, link=lk, landmark_strokes_mm=tuple(float(s) for s in strokes),
        joint_rmse_deg=joint_rmse,  # type: ignore[arg-type]
        objective=float(np.sum(w * np.abs(e))),
        constraints_ok=all(m >= -FEASIBILITY_TOL for n, m in margins.items() if enforced[n]),
        violated=tuple(sorted(n for n, m in margins.items() if m < -FEASIBILITY_TOL)),
        worst_constraint=worst, worst_margin=margins[worst], path_mcp_max_rad=top,
        iterations=int(res.nit), seconds=time.perf_counter() - t0)


def start_points(link: LinkageParams, cfg: SynthesisCfg) -> list[LinkageParams]:
    """The given design and `starts - 1` seeded perturbations of it, clipped to the bounds."""
    rng = np.random.default_rng(cfg.seed + DIGITS.index(link.digit))
    out = [link]
    for _ in range(cfg.starts - 1):
        values = {}
        for n in design_fields(link):
            lo, hi = cfg.bounds.of(n)
            v = getattr(link, n) * (1 + cfg.start_spread * rng.uniform(-1, 1))
            values[n] = float(np.clip(v, lo, hi))
        out.append(link.with_design(**values))
    return out


def _best(runs: list[DigitSynthesis]) -> DigitSynthesis:
    return min(runs, key=lambda r: (not r.constraints_ok, r.objective))


def _run_one(job: tuple) -> DigitSynthesis:
    link, limits, angles, weights, cfg = job
    return synthesize_digit(link, limits, angles, weights, cfg)


def synthesize(params: GloveParams, landmarks: Landmarks, cfg: SynthesisCfg | None = None,
               on_digit: Callable[[DigitSynthesis], None] | None = None) -> SynthesisResult:
    """Synthesize all five digits against the landmarks, starting from `params`."""
    cfg = cfg or SynthesisCfg()
    t0 = time.perf_counter()
    jobs = []
    for digit in DIGITS:
        angles, weights = landmarks.digit(digit)
        jobs += [(start, params.joint_limits, angles, weights, cfg)
                 for start in start_points(params.digit(digit), cfg)]
    if cfg.workers > 1 and len(jobs) > 1:
        import multiprocessing as mp
        from concurrent.futures import ProcessPoolExecutor

        # spawn, not fork: the caller may hold threads (a server, torch) that fork would copy.
        with ProcessPoolExecutor(cfg.workers, mp_context=mp.get_context("spawn")) as pool:
            runs = list(pool.map(_run_one, jobs))
    else:
        runs = [_run_one(j) for j in jobs]
    out: dict[str, DigitSynthesis] = {}
    for digit in DIGITS:
        mine = [r for r in runs if r.digit == digit]
        best = _best(mine)
        out[digit] = replace(best, seconds=sum(r.seconds for r in mine))
        if on_digit is not None:
            on_digit(out[digit])
    return SynthesisResult(out, landmarks.name, time.perf_counter() - t0)


def landmarks_from_params(params: GloveParams, mcp_rad: FloatArray,
                          cmc_rad: FloatArray | None = None) -> Landmarks:
    """Landmarks the glove itself produces at the given MCP angles (for recovery tests)."""
    mcp_rad = np.asarray(mcp_rad, dtype=float)
    cols = []
    for digit in DIGITS:
        link = params.digit(digit)
        ev = _evaluate(link, params.joint_limits, mcp_rad)
        if link.is_thumb:
            cmc = np.zeros_like(mcp_rad) if cmc_rad is None else np.asarray(cmc_rad, float)
            cols.append(np.stack([cmc, ev.angles[:, 0], ev.angles[:, 2]], axis=-1))
        else:
            cols.append(ev.angles)
    angles = np.concatenate(cols, axis=-1)
    weights = np.tile(np.array([0.0, 1.0, 0.5] + [1.0, 1.0, 0.5] * 4), (len(mcp_rad), 1))
    return Landmarks(angles, weights, "generated")


def constraint_margins(link: LinkageParams, limits: JointLimits, mcp_max_rad: float,
                       samples: int = 32) -> dict[str, float]:
    """Smallest margin of each constraint along the path to `mcp_max_rad` (>= 0 holds).

    This is the check behind `DigitSynthesis.constraints_ok` (with `path_mcp_max_rad` and
    `SynthesisCfg.check_samples`); a margin counts as held down to -`FEASIBILITY_TOL`.
    """
    ev = _evaluate(link, limits, np.linspace(mcp_max_rad / samples, mcp_max_rad, samples))
    out: dict[str, float] = {}
    for name, m in zip(ev.names, ev.margins, strict=True):
        out[name] = min(out.get(name, math.inf), float(m))
    return out
