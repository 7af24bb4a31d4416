"""RCHM digit kinematics: one actuator stroke -> coupled MCP, PIP, DIP angles -> fingertip.

The driving chain (i = 1) at the MCP turns actuator travel into the MCP angle; the measuring
chain (i = 2) turns that angle into rack travel on the proximal link; the rack-and-pinion
passes that travel, reversed, to the PIP's driving chain, and so on to the DIP, which has
only a driving chain (paper Sec. 2.1-2.2, DESIGN.md). The thumb's planar part has an MCP
pair and an IP driving chain (stored as "dip"). Frames: in the digit's flexion plane, x
points along the proximal link at full extension and y toward the palm (flexion positive),
so Eq. 1 reads tip = l_p e^{i t1} + l_m e^{i (t1 + t2)} + l_d e^{i (t1 + t2 + t3)}.

Validity: a stroke is valid when every chain assembles, every driving chain is on its
monotonic branch, and every joint stays inside Eqs. 11-13. `stroke_range_mm` gives that
interval; outside it the functions raise or flag, and never return NaN.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import numpy as np
from numpy.typing import ArrayLike, NDArray
from scipy.optimize import brentq

from glove.params import JointLimits, LinkageParams
from glove.slider_crank import AssemblyError, FloatArray, SliderCrank


class KinematicsRangeError(ValueError):
    """A stroke or angle outside the range over which the mechanism is assembled and valid."""


@dataclass(frozen=True)
class DigitChains:
    """The slider-cranks of one digit, in transmission order."""

    mcp_drive: SliderCrank
    mcp_measure: SliderCrank
    pip_drive: SliderCrank | None
    pip_measure: SliderCrank | None
    dip_drive: SliderCrank

    @staticmethod
    def of(link: LinkageParams) -> DigitChains:
        if link.is_thumb:
            return DigitChains(
                mcp_drive=SliderCrank(link.h_mcp, link.l_mcp_1, link.alpha_mcp_1),
                mcp_measure=SliderCrank(link.h_mcp, link.l_mcp_2, link.alpha_mcp_2),
                pip_drive=None, pip_measure=None,
                dip_drive=SliderCrank(link.h_dip, link.l_dip_1, link.alpha_dip_1),
            )
        assert link.h_pip is not None and link.l_pip_1 is not None and link.l_pip_2 is not None
        assert link.alpha_pip_1 is not None and link.alpha_pip_2 is not None
        return DigitChains(
            mcp_drive=SliderCrank(link.h_mcp, link.l_mcp_1, link.alpha_mcp_1),
            mcp_measure=SliderCrank(link.h_mcp, link.l_mcp_2, link.alpha_mcp_2),
            pip_drive=SliderCrank(link.h_pip, link.l_pip_1, link.alpha_pip_1),
            pip_measure=SliderCrank(link.h_pip, link.l_pip_2, link.alpha_pip_2),
            dip_drive=SliderCrank(link.h_dip, link.l_dip_1, link.alpha_dip_1),
        )


@dataclass(frozen=True)
class DigitPose:
    """Coupled pose for each stroke (arrays of equal length).

    Entries whose `valid` is False hold the pose at the nearest end of the valid stroke
    range, which is where the mechanism stops; they are never NaN.
    """

    stroke_mm: FloatArray
    mcp_rad: FloatArray
    pip_rad: FloatArray     # all zeros for the thumb (it has no PIP)
    dip_rad: FloatArray     # the thumb's IP joint
    tip_mm: FloatArray      # (N, 2) fingertip in the flexion plane, Eq. 1
    valid: NDArray[np.bool_]

    def angles_deg(self) -> FloatArray:
        """(N, 3) MCP, PIP, DIP in degrees."""
        return np.degrees(np.stack([self.mcp_rad, self.pip_rad, self.dip_rad], axis=-1))


@dataclass(frozen=True)
class StrokeRange:
    """The closed stroke interval [0, max] over which the digit is valid."""

    min_mm: float
    max_mm: float
    mcp_max_rad: float
    limited_by: str  # which condition ends the range

    def contains(self, stroke_mm: ArrayLike, tol_mm: float = 1e-9) -> NDArray[np.bool_]:
        x = np.asarray(stroke_mm, dtype=float)
        return np.isfinite(x) & (x >= self.min_mm - tol_mm) & (x <= self.max_mm + tol_mm)


def _angles_from_mcp(ch: DigitChains, mcp: FloatArray) -> tuple[FloatArray, FloatArray]:
    """PIP and DIP angles coupled to MCP angles (raises AssemblyError where impossible)."""
    rack1 = ch.mcp_measure.displacement_mm(mcp)
    if ch.pip_drive is None:
        return np.zeros_like(mcp), ch.dip_drive.angle_rad(rack1)
    assert ch.pip_measure is not None
    pip = ch.pip_drive.angle_rad(rack1)
    rack2 = ch.pip_measure.displacement_mm(pip)
    return pip, ch.dip_drive.angle_rad(rack2)


def fingertip_mm(link: LinkageParams, mcp: FloatArray, pip: FloatArray, dip: FloatArray
                 ) -> FloatArray:
    """Eq. 1: fingertip position (N, 2) in mm in the flexion plane."""
    l_m = link.l_m or 0.0
    z = (link.l_p * np.exp(1j * mcp) + l_m * np.exp(1j * (mcp + pip))
         + link.l_d * np.exp(1j * (mcp + pip + dip)))
    return np.stack([z.real, z.imag], axis=-1)


def _condition_margins(link: LinkageParams, limits: JointLimits, mcp: float) -> dict[str, float]:
    """Signed margins (> 0 inside) of every validity condition at one MCP angle."""
    ch = DigitChains.of(link)
    out: dict[str, float] = {"mcp_limit": limits.mcp_rad[1] - mcp,
                             "mcp_assembly": float(ch.mcp_drive.assembly_margin_mm2(mcp)),
                             "mcp_measure_assembly":
                                 float(ch.mcp_measure.assembly_margin_mm2(mcp))}
    out["mcp_monotonic"] = float(ch.mcp_drive.ddisp_dtheta_mm(mcp)) if min(
        out["mcp_assembly"], out["mcp_measure_assembly"]) > 0 else -1.0
    if min(out.values()) <= 0:
        return out
    try:
        pip, dip = _angles_from_mcp(ch, np.asarray(mcp))
    except AssemblyError:
        out["coupling_reach"] = -1.0
        return out
    pip_f, dip_f = float(pip), float(dip)
    if ch.pip_drive is not None:
        assert ch.pip_measure is not None
        out["pip_limit"] = limits.pip_rad[1] - pip_f
        out["pip_monotonic"] = float(ch.pip_drive.ddisp_dtheta_mm(pip_f))
        out["pip_measure_assembly"] = float(ch.pip_measure.assembly_margin_mm2(pip_f))
    out["dip_limit"] = limits.dip_rad[1] - dip_f
    out["dip_assembly"] = float(ch.dip_drive.assembly_margin_mm2(dip_f))
    out["dip_monotonic"] = float(ch.dip_drive.ddisp_dtheta_mm(dip_f)) if out[
        "dip_assembly"] > 0 else -1.0
    return out


def _margin(link: LinkageParams, limits: JointLimits, mcp: float) -> tuple[float, str]:
    m = _condition_margins(link, limits, mcp)
    key = min(m, key=m.get)  # type: ignore[arg-type]
    return m[key], key


def compute_stroke_range(link: LinkageParams, limits: JointLimits, samples: int = 400
                         ) -> StrokeRange:
    """The stroke interval from full extension to the first pose that breaks a condition."""
    ch = DigitChains.of(link)
    for chain_name, chain in (("mcp_drive", ch.mcp_drive), ("mcp_measure", ch.mcp_measure),
                              ("pip_drive", ch.pip_drive), ("pip_measure", ch.pip_measure),
                              ("dip_drive", ch.dip_drive)):
        if chain is not None and not chain.assembles(0.0):
            raise KinematicsRangeError(
                f"{link.digit}: {chain_name} does not assemble at full extension "
                f"(connector {chain.l_mm:.2f} mm too short for h={chain.h_mm:.2f} mm)")
    grid = np.linspace(0.0, limits.mcp_rad[1], samples)
    prev = 0.0
    for mcp in grid[1:]:
        m, _ = _margin(link, limits, float(mcp))
        if m <= 0:
            hi = brentq(lambda t: _margin(link, limits, t)[0], prev, float(mcp), xtol=1e-13)
            # Step just inside so the end pose itself is valid.
            end = hi - 1e-10
            _, why = _margin(link, limits, hi + 1e-9)
            return StrokeRange(0.0, float(ch.mcp_drive.displacement_mm(end)), end, why)
        prev = float(mcp)
    end = float(grid[-1])
    return StrokeRange(0.0, float(ch.mcp_drive.displacement_mm(end)), end, "mcp_limit")


@lru_cache(maxsize=256)
def stroke_range(link: LinkageParams, limits: JointLimits) -> StrokeRange:
    """Cached `compute_stroke_range` (parameters are frozen and hashable)."""
    return compute_stroke_range(link, limits)


def forward(link: LinkageParams, limits: JointLimits, stroke_mm: ArrayLike, *,
            strict: bool = True) -> DigitPose:
    """Coupled pose for each stroke (mm). strict: raise on any invalid stroke, else flag it."""
    x = np.atleast_1d(np.asarray(stroke_mm, dtype=float))
    rng = stroke_range(link, limits)
    valid = rng.contains(x)
    if strict and not np.all(valid):
        bad = x[~valid][0]
        raise KinematicsRangeError(
            f"{link.digit}: stroke {bad} mm outside the valid range "
            f"[{rng.min_mm:.3f}, {rng.max_mm:.3f}] mm (limited by {rng.limited_by})")
    xc = np.clip(np.nan_to_num(x, nan=0.0, posinf=rng.max_mm, neginf=0.0), rng.min_mm, rng.max_mm)
    ch = DigitChains.of(link)
    mcp = np.minimum(ch.mcp_drive.angle_rad(xc), rng.mcp_max_rad)
    pip, dip = _angles_from_mcp(ch, mcp)
    return DigitPose(stroke_mm=x if strict else xc, mcp_rad=mcp, pip_rad=pip, dip_rad=dip,
                     tip_mm=fingertip_mm(link, mcp, pip, dip), valid=valid)


def stroke_for_mcp(link: LinkageParams, limits: JointLimits, mcp_rad: ArrayLike) -> FloatArray:
    """Inverse: the actuator stroke (mm) that gives a wanted MCP angle."""
    mcp = np.atleast_1d(np.asarray(mcp_rad, dtype=float))
    rng = stroke_range(link, limits)
    bad = ~np.isfinite(mcp) | (mcp < -1e-12) | (mcp > rng.mcp_max_rad + 1e-12)
    if np.any(bad):
        raise KinematicsRangeError(
            f"{link.digit}: MCP angle {np.degrees(mcp[bad][0]):.3f} deg outside the reachable "
            f"range [0, {np.degrees(rng.mcp_max_rad):.3f}] deg")
    return DigitChains.of(link).mcp_drive.displacement_mm(np.clip(mcp, 0.0, rng.mcp_max_rad))


def joint_rates(link: LinkageParams, pose: DigitPose) -> FloatArray:
    """(N, 3) d(theta_mcp, theta_pip, theta_dip)/d(stroke) in rad/mm, from the chain rule."""
    ch = DigitChains.of(link)
    d_mcp = 1.0 / ch.mcp_drive.ddisp_dtheta_mm(pose.mcp_rad)
    rack1 = ch.mcp_measure.ddisp_dtheta_mm(pose.mcp_rad) * d_mcp
    if ch.pip_drive is None:
        d_pip = np.zeros_like(d_mcp)
        d_dip = rack1 / ch.dip_drive.ddisp_dtheta_mm(pose.dip_rad)
    else:
        assert ch.pip_measure is not None
        d_pip = rack1 / ch.pip_drive.ddisp_dtheta_mm(pose.pip_rad)
        rack2 = ch.pip_measure.ddisp_dtheta_mm(pose.pip_rad) * d_pip
        d_dip = rack2 / ch.dip_drive.ddisp_dtheta_mm(pose.dip_rad)
    return np.stack([d_mcp, d_pip, d_dip], axis=-1)


def tip_velocity_mm_per_mm(link: LinkageParams, pose: DigitPose) -> FloatArray:
    """(N, 2) fingertip displacement per mm of actuator stroke."""
    r = joint_rates(link, pose)
    a1 = pose.mcp_rad
    a2 = a1 + pose.pip_rad
    a3 = a2 + pose.dip_rad
    w1, w2, w3 = r[:, 0], r[:, 0] + r[:, 1], r[:, 0] + r[:, 1] + r[:, 2]
    l_m = link.l_m or 0.0
    dz = 1j * (link.l_p * np.exp(1j * a1) * w1 + l_m * np.exp(1j * a2) * w2
               + link.l_d * np.exp(1j * a3) * w3)
    return np.stack([dz.real, dz.imag], axis=-1)


def force_ratio(link: LinkageParams, limits: JointLimits, stroke_mm: ArrayLike) -> FloatArray:
    """R(p) of Eq. 18: fingertip force along its motion per newton of actuator force.

    From virtual work on a lossless linkage, F_m dx = F_tip |d p_tip|, so R = 1 / |dp_tip/dx|.
    """
    pose = forward(link, limits, stroke_mm)
    return 1.0 / np.linalg.norm(tip_velocity_mm_per_mm(link, pose), axis=-1)
