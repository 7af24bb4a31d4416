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
IndexArray = NDArray[np.intp]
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
_FD_STEP = 1.4901161193847656e-08   # sqrt(machine epsilon), in the unit-scaled variables
_TARGET_MARGIN = 10.0 * FEASIBILITY_TOL
"""What the optimizer asks of each margin: a stalled SLSQP stops a hair outside an active
constraint, and aiming this far inside keeps that hair on the held side of the check."""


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


def _slope(h: float, l_: float, a: float, th: FloatArray) -> FloatArray:
    """d'(theta) * sqrt(l^2 - h^2 (1 - sin phi)^2) / (h l): the sign of the chain's slope.

    Positive on the monotonic branch, like d'(theta) itself, but bounded (|.| <= 2) where
    d'(theta) runs off to infinity at the assembly edge, so SLSQP's linearization of it
    stays sound; unitless.
    """
    phi = a + th
    root = np.sqrt(np.maximum(l_ * l_ - (h * (1.0 - np.sin(phi))) ** 2, 0.0))
    return (np.sin(phi) * root + h * (1.0 - np.sin(phi)) * np.cos(phi)) / l_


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
    sizes: tuple[tuple[str, int], ...]   # (constraint name, how many margins), in order

    @property
    def names(self) -> tuple[str, ...]:
        """The constraint name of each margin (built on demand: the optimizer never asks)."""
        return tuple(n for n, k in self.sizes for _ in range(k))


def _evaluate(link: LinkageParams, limits: JointLimits, mcp: FloatArray) -> _Eval:
    """Coupled angles along MCP angles plus the signed margin of every constraint.

    Batched too: with every design field of `link` a (B, 1) array and `mcp` (B, N), each
    row is one design (the optimizer's finite differences in one call); margins are then
    (B, M) and angles (B, N, 3).
    """
    L = link
    parts: list[tuple[str, FloatArray]] = []

    def once(v: FloatArray | float) -> FloatArray:   # a per-design scalar, (1,) or (B, 1)
        return np.atleast_1d(np.asarray(v, dtype=float))

    _, m = _disp(L.h_mcp, L.l_mcp_1, L.alpha_mcp_1, mcp)
    parts.append(("assembly_mcp_1", m))
    parts.append(("monotonic_mcp_1", _slope(L.h_mcp, L.l_mcp_1, L.alpha_mcp_1, mcp)))
    rack1, m = _disp(L.h_mcp, L.l_mcp_2, L.alpha_mcp_2, mcp)
    parts.append(("assembly_mcp_2", m))
    parts.append(("monotonic_mcp_2", _slope(L.h_mcp, L.l_mcp_2, L.alpha_mcp_2, mcp)))
    parts.append(("eq11_mcp", limits.mcp_rad[1] - mcp))
    rack1_max = np.max(rack1, axis=-1, keepdims=True)
    if L.is_thumb:
        pip = np.zeros_like(mcp)
        dip, m = _inverse(L.h_dip, L.l_dip_1, L.alpha_dip_1, rack1)
        parts.append(("reach_dip_1", m))
        parts.append(("eq14_rack", once(
            L.l_p - L.h_mcp * np.cos(L.alpha_mcp_1) - L.h_dip * np.cos(L.alpha_dip_1)
            - 2.0 * rack1_max)))
    else:
        if (L.l_m is None or L.h_pip is None or L.l_pip_1 is None or L.l_pip_2 is None
                or L.alpha_pip_1 is None or L.alpha_pip_2 is None):
            raise ValueError(f"{L.digit}: a finger needs l_m, h_pip, l_pip_1/2, alpha_pip_1/2")
        pip, m = _inverse(L.h_pip, L.l_pip_1, L.alpha_pip_1, rack1)
        parts.append(("reach_pip_1", m))
        parts.append(("monotonic_pip_1", _slope(L.h_pip, L.l_pip_1, L.alpha_pip_1, pip)))
        rack2, m = _disp(L.h_pip, L.l_pip_2, L.alpha_pip_2, pip)
        parts.append(("assembly_pip_2", m))
        parts.append(("monotonic_pip_2", _slope(L.h_pip, L.l_pip_2, L.alpha_pip_2, pip)))
        dip, m = _inverse(L.h_dip, L.l_dip_1, L.alpha_dip_1, rack2)
        parts.append(("reach_dip_1", m))
        parts.append(("eq12_pip", limits.pip_rad[1] - pip))
        parts.append(("eq12_pip_low", pip - limits.pip_rad[0]))
        parts.append(("eq14_rack", once(
            L.l_p - L.h_mcp * np.cos(L.alpha_mcp_1) - L.h_pip * np.cos(L.alpha_pip_2)
            - 2.0 * rack1_max)))
        # Eq. 15 names alpha_dip,2, which the DIP (driving chain only) does not have: read
        # it as the DIP's one crank angle.
        parts.append(("eq15_rack", once(
            L.l_m - L.h_pip * np.cos(L.alpha_pip_1) - L.h_dip * np.cos(L.alpha_dip_1)
            - 2.0 * np.max(rack2, axis=-1, keepdims=True))))
        parts.append(("eq16_h", once(L.h_mcp - L.h_pip)))
        parts.append(("eq17_h", once(L.h_pip - L.h_dip)))
    parts.append(("monotonic_dip_1", _slope(L.h_dip, L.l_dip_1, L.alpha_dip_1, dip)))
    parts.append(("eq13_dip", limits.dip_rad[1] - dip))
    parts.append(("eq13_dip_low", dip - limits.dip_rad[0]))
    if L.is_thumb:
        parts.append(("eq17_h", once(L.h_mcp - L.h_dip)))
    lead = np.shape(mcp)[:-1]
    sizes = tuple((n, int(np.shape(v)[-1])) for n, v in parts)
    margins = np.concatenate([np.broadcast_to(v, lead + np.shape(v)[-1:]) for _, v in parts],
                             axis=-1)
    return _Eval(np.stack([mcp, pip, dip], axis=-1), margins, sizes)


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
    path_samples: int = 64
    """Points from extension to the last landmark at which the optimizer enforces the
    constraints; equal to `check_samples`, it enforces them at exactly the checked points."""
    rack_constraints: bool = True
    """Enforce Eqs. 14-15. In the DESIGN.md reading of Eqs. 2-7 the paper's own Table 2
    breaks them already at small flexion (see `constraint_margins`), so a study may need
    them off; the result always says whether they hold."""
    max_iter: int = 300
    tol: float = 1e-9
    starts: int = 2
    """Local SLSQP runs per digit: from the given design, then from seeded perturbations of
    it (the problem has many local minima); the best feasible run wins. Two starts and the
    retries below keep a full synthesis inside its 30 s budget on two cores."""
    retry_starts: int = 6
    """Further seeded starts, `workers` at a time, for a digit none of whose runs so far
    passes the check; they stop at the first round with a feasible run."""
    start_spread: float = 0.25
    seed: int = 0
    workers: int = 2
    """Processes for the (digit, start) runs; 1 runs them in this process."""
    check_samples: int = 64
    """Points along the path at which the result's constraints are checked
    (`constraint_margins`); never sparser than `path_samples`, so a violation between the
    optimizer's points would show."""
    polish_runs: int = 2
    """SLSQP restarts from a run's end point while it fails the check."""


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
    starts_run: int = 1                         # SLSQP starts run for this digit, retries too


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


def _glove_angles(link: LinkageParams, target: FloatArray) -> tuple[IndexArray, IndexArray]:
    """Which glove joints compare with which landmark columns: (glove idx, landmark idx)."""
    if link.is_thumb:  # glove mcp, ip  vs  landmark mcp, ip
        return np.array([0, 2], dtype=np.intp), np.array([1, 2], dtype=np.intp)
    return np.arange(3, dtype=np.intp), np.arange(3, dtype=np.intp)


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
        """One design from (n,) unit variables, or B designs from (B, n) (fields (B, 1))."""
        x = lo + u * span
        if x.ndim == 1:
            return link.with_design(**{n: float(v) for n, v in zip(names, x[:nd], strict=True)}
                                    ), x[nd:]
        return link.with_design(**{n: x[:, i:i + 1] for i, n in enumerate(names)}), x[:, nd:]

    def path(mcp_k: FloatArray) -> FloatArray:
        # The path starts one step past extension: at theta = 0 every angle is 0 whatever
        # the design, and those constant constraints only degrade SLSQP's subproblem. Its
        # points are the check's (`constraint_margins`) when path_samples == check_samples.
        n = cfg.path_samples
        top = np.max(mcp_k, axis=-1)
        return np.concatenate([np.linspace(top / n, top, n, axis=-1), mcp_k], axis=-1)

    def errors_deg(u: FloatArray) -> FloatArray:
        lk, mcp_k = unpack(u)
        return np.degrees(_evaluate(lk, limits, mcp_k).angles[..., gi] - tgt)

    def objective(u: FloatArray) -> FloatArray:
        e = errors_deg(u)
        return np.sum(w * np.sqrt(e * e + _EPS_DEG**2), axis=(-2, -1))

    def constraints(u: FloatArray) -> FloatArray:
        lk, mcp_k = unpack(u)
        m = _evaluate(lk, limits, path(mcp_k)).margins
        return (m if cfg.rack_constraints else m[..., keep]) - _TARGET_MARGIN

    def jacobian(fun: Callable[[FloatArray], FloatArray]) -> Callable[[FloatArray], FloatArray]:
        """Forward differences inside the unit box, all n of them in one batched call."""
        def jac(u: FloatArray) -> FloatArray:
            step = np.where(u + _FD_STEP <= 1.0, _FD_STEP, -_FD_STEP)
            f = fun(np.vstack([u, u + np.diag(step)]))
            return ((f[1:] - f[0]) / step[:, None]).T
        return jac

    probe = _evaluate(link, limits, np.linspace(0.1, 0.2, cfg.path_samples + k))
    keep = np.array([not n.startswith(("eq14", "eq15")) for n in probe.names])
    obj_grad = jacobian(lambda U: objective(U)[:, None])
    cons_jac = jacobian(constraints)

    def run(u: FloatArray) -> tuple[FloatArray, int, dict[str, float], bool]:
        res = minimize(lambda v: float(objective(v)), u, jac=lambda v: obj_grad(v)[0],
                       method="SLSQP", bounds=[(0.0, 1.0)] * len(u),
                       constraints=[{"type": "ineq", "fun": constraints, "jac": cons_jac}],
                       options={"maxiter": cfg.max_iter, "ftol": cfg.tol})
        lk, mcp_k = unpack(res.x)
        # The flag, the violations and the worst margin come from the same evaluation a user
        # can repeat (`constraint_margins` along the recorded path), not the optimizer's.
        margins = constraint_margins(lk, limits, float(np.max(mcp_k)), cfg.check_samples)
        held = all(m >= -FEASIBILITY_TOL for n, m in margins.items()
                   if cfg.rack_constraints or not n.startswith(("eq14", "eq15")))
        return res.x, int(res.nit), margins, held

    def violation(u: FloatArray) -> tuple[float, FloatArray]:
        """Sum of squared constraint violations and its gradient (feasibility phase)."""
        g = np.minimum(constraints(u), 0.0)
        return float(g @ g), 2.0 * g @ cons_jac(u)

    if violation(u0)[0] > 0.0:
        # Feasibility first: from a start outside the constraints (Table 2 itself breaks
        # Eq. 15) SLSQP often finds its linearized constraints incompatible and stops; the
        # nearest point that satisfies them is a start it can work from.
        u0 = minimize(violation, u0, jac=True, method="L-BFGS-B",
                      bounds=[(0.0, 1.0)] * len(u0),
                      options={"maxiter": cfg.max_iter, "ftol": 1e-15, "gtol": 1e-12}).x
    x, iterations, margins, held = run(u0)
    for _ in range(cfg.polish_runs):
        # SLSQP stalls on a line search with its quasi-Newton Hessian gone stale, a hair
        # outside an active constraint; a fresh run from where it stopped mostly finishes.
        if held:
            break
        x, more, margins, held = run(x)
        iterations += more
    lk, mcp_k = unpack(x)
    top = float(np.max(mcp_k))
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
        iterations=iterations, seconds=time.perf_counter() - t0)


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
    """Synthesize all five digits against the landmarks, starting from `params`.

    Each digit runs `cfg.starts` starts; one whose runs all fail the constraint check gets
    further seeded starts (`cfg.retry_starts`, `cfg.workers` per round) until one holds.
    """
    cfg = cfg or SynthesisCfg()
    t0 = time.perf_counter()
    seeds = replace(cfg, starts=cfg.starts + cfg.retry_starts)
    queue = {d: start_points(params.digit(d), seeds) for d in DIGITS}
    runs: dict[str, list[DigitSynthesis]] = {d: [] for d in DIGITS}
    busy = dict.fromkeys(DIGITS, 0)

    def job(digit: str) -> tuple:
        angles, weights = landmarks.digit(digit)
        busy[digit] += 1
        return queue[digit].pop(0), params.joint_limits, angles, weights, cfg

    def next_jobs() -> list[tuple]:
        out = []
        for d in DIGITS:
            if not runs[d] and not busy[d]:      # first round: the configured starts
                out += [job(d) for _ in range(min(cfg.starts, len(queue[d])))]
            elif not busy[d] and not any(r.constraints_ok for r in runs[d]):
                out += [job(d) for _ in range(min(max(cfg.workers, 1), len(queue[d])))]
        return out

    if cfg.workers > 1:
        import multiprocessing as mp
        from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

        # spawn, not fork: the caller may hold threads (a server, torch) that fork would copy.
        with ProcessPoolExecutor(cfg.workers, mp_context=mp.get_context("spawn")) as pool:
            futures = {pool.submit(_run_one, j) for j in next_jobs()}
            while futures:
                done, futures = wait(futures, return_when=FIRST_COMPLETED)
                for f in done:
                    r = f.result()
                    runs[r.digit].append(r)
                    busy[r.digit] -= 1
                futures |= {pool.submit(_run_one, j) for j in next_jobs()}
    else:
        while jobs := next_jobs():
            for j in jobs:
                r = _run_one(j)
                runs[r.digit].append(r)
                busy[r.digit] -= 1
    out: dict[str, DigitSynthesis] = {}
    for digit in DIGITS:
        mine = runs[digit]
        out[digit] = replace(_best(mine), seconds=sum(r.seconds for r in mine),
                             starts_run=len(mine))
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
