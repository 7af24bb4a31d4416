"""Thumb kinematics: the CMC spatial chain (Eqs. 8-9), then the planar MCP/IP linkage.

Frames follow the paper: C0 is the CMC origin with R_C0 = I; each frame C_j sits on joint
j's axis with z_j along the axis and x_j toward the next joint. C1 is the active thenar
joint, C2 passive, C3 the thumb MCP. The thumb's planar MCP/IP linkage moves in the x-y
plane of C3 (its x axis along the metacarpal continues into the proximal phalanx).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike

from glove.kinematics import DigitPose, forward
from glove.params import GloveParams, ThumbCmcParams
from glove.slider_crank import FloatArray


def rot_x(a: float) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> FloatArray:
    c, s = np.cos(a), np.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def frame_rotation(beta_xyz_rad: tuple[float, float, float], theta_rad: float) -> FloatArray:
    """The per-joint factor of Eq. 8: Rz(beta_z) Ry(beta_y) Rx(beta_x) Rz(theta)."""
    bx, by, bz = beta_xyz_rad
    return rot_z(bz) @ rot_y(by) @ rot_x(bx) @ rot_z(theta_rad)


@dataclass(frozen=True)
class CmcFrames:
    """Orientations (3x3) and origins (mm) of frames C0..C3."""

    rotations: tuple[FloatArray, FloatArray, FloatArray, FloatArray]
    origins_mm: tuple[FloatArray, FloatArray, FloatArray, FloatArray]


def cmc_frames(cmc: ThumbCmcParams, theta_c1_rad: float, theta_c2_rad: float = 0.0
               ) -> CmcFrames:
    """Eqs. 8-9 from C0 (identity, origin) through C1 (active) and C2 (passive) to C3."""
    for name, val, (lo, hi) in (("theta_c1", theta_c1_rad, cmc.c1_range_rad),
                                ("theta_c2", theta_c2_rad, cmc.c2_range_rad)):
        if not np.isfinite(val) or not lo - 1e-12 <= val <= hi + 1e-12:
            raise ValueError(f"{name} = {np.degrees(val):.3f} deg outside "
                             f"[{np.degrees(lo):.1f}, {np.degrees(hi):.1f}] deg")
    r0 = np.eye(3)
    p0 = np.zeros(3)
    r1 = r0 @ frame_rotation(cmc.beta_c1_rad, theta_c1_rad)
    p1 = r0 @ np.asarray(cmc.p_c0_c1_mm) + p0
    r2 = r1 @ frame_rotation(cmc.beta_c2_rad, theta_c2_rad)
    p2 = r1 @ np.asarray(cmc.p_c1_c2_mm) + p1
    # C3 (thumb MCP) has no fixed rotation of its own: the planar linkage starts there.
    r3 = r2
    p3 = r2 @ np.array([cmc.l_c2_c3_mm, 0.0, 0.0]) + p2
    return CmcFrames((r0, r1, r2, r3), (p0, p1, p2, p3))


@dataclass(frozen=True)
class ThumbPose:
    frames: CmcFrames
    planar: DigitPose
    mcp_mm: FloatArray      # (3,) thumb MCP joint in the C0 frame
    ip_mm: FloatArray       # (N, 3) IP joint
    tip_mm: FloatArray      # (N, 3) thumb tip


def thumb_forward(params: GloveParams, theta_c1_rad: float, stroke_mm: ArrayLike,
                  theta_c2_rad: float = 0.0, *, strict: bool = True) -> ThumbPose:
    """Thumb tip in the CMC (C0) frame for a thenar angle and a thumb actuator stroke."""
    link = params.digit("thumb")
    frames = cmc_frames(params.thumb_cmc, theta_c1_rad, theta_c2_rad)
    planar = forward(link, params.joint_limits, stroke_mm, strict=strict)
    r3, p3 = frames.rotations[3], frames.origins_mm[3]
    ip_plane = link.l_p * np.stack([np.cos(planar.mcp_rad), np.sin(planar.mcp_rad)], axis=-1)

    def lift(xy: FloatArray) -> FloatArray:
        xyz = np.concatenate([xy, np.zeros((xy.shape[0], 1))], axis=-1)
        return xyz @ r3.T + p3

    return ThumbPose(frames, planar, p3, lift(ip_plane), lift(planar.tip_mm))
