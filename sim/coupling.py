"""Joint couplings of one digit: quartic fits of MCP/PIP/DIP angle against actuator stroke.

MuJoCo's joint equality constrains `joint1 = a0 + a1 x + a2 x^2 + a3 x^3 + a4 x^4` with x the
stroke of `joint2` (m, both reference positions 0). The coefficients are a least-squares fit
to `glove.kinematics.forward` over the digit's valid stroke range (paper Eqs. 2-7 in the
reading of DESIGN.md); `fit_error_deg` reports how far the fit strays from the kinematics.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np

from glove.kinematics import forward, stroke_range
from glove.params import JointLimits, LinkageParams

MM = 1e-3
_SAMPLES = 200


@dataclass(frozen=True)
class DigitCoupling:
    """Quartic coupling of one digit. Angles in rad, stroke in m."""

    digit: str
    stroke_max_m: float
    mcp: tuple[float, ...]        # polycoef a0..a4, rad per m^k
    pip: tuple[float, ...] | None  # None for the thumb (no PIP)
    dip: tuple[float, ...]        # thumb: interphalangeal joint
    angle_max_rad: tuple[float, float, float]  # joint angles at full stroke (mcp, pip, dip)
    fit_error_deg: float          # max |fit - kinematics| over the valid stroke, all joints

    def angles(self, stroke_m: np.ndarray) -> np.ndarray:
        """(N, 3) fitted MCP, PIP, DIP angles (rad) for strokes in m."""
        x = np.asarray(stroke_m, dtype=float)
        out = [np.polynomial.polynomial.polyval(x, c) if c is not None else np.zeros_like(x)
               for c in (self.mcp, self.pip, self.dip)]
        return np.stack(out, axis=-1)


def _fit(x: np.ndarray, y: np.ndarray) -> tuple[float, ...]:
    """Near-minimax quartic (Lawson's iteratively reweighted least squares)."""
    a = np.stack([x**k for k in range(5)], axis=-1)
    w = np.ones_like(x)
    coef = np.zeros(5)
    for _ in range(30):
        sw = np.sqrt(w)
        coef, *_ = np.linalg.lstsq(a * sw[:, None], y * sw, rcond=None)
        r = np.abs(a @ coef - y)
        w = w * (r + 1e-12)
        w /= w.sum()
    return tuple(map(float, coef))


@lru_cache(maxsize=64)
def fit_coupling(link: LinkageParams, limits: JointLimits) -> DigitCoupling:
    """Fit the quartic couplings of one digit to its RCHM kinematics."""
    rng = stroke_range(link, limits)
    x_mm = np.linspace(rng.min_mm, rng.max_mm, _SAMPLES)
    pose = forward(link, limits, x_mm)
    x = x_mm * MM
    mcp, dip = _fit(x, pose.mcp_rad), _fit(x, pose.dip_rad)
    pip = None if link.is_thumb else _fit(x, pose.pip_rad)
    c = DigitCoupling(link.digit, rng.max_mm * MM, mcp, pip, dip,
                      (float(pose.mcp_rad[-1]), float(pose.pip_rad[-1]),
                       float(pose.dip_rad[-1])), 0.0)
    # Check on a finer grid than the fit used.
    xf_mm = np.linspace(rng.min_mm, rng.max_mm, 4 * _SAMPLES)
    ref = forward(link, limits, xf_mm).angles_deg()
    err = float(np.max(np.abs(np.degrees(c.angles(xf_mm * MM)) - ref)))
    return DigitCoupling(c.digit, c.stroke_max_m, c.mcp, c.pip, c.dip, c.angle_max_rad, err)
