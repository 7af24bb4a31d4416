"""Whole-glove pose in 3D: every link's transform in the hand frame from actuator states.

Hand frame (mm): x toward the fingertips, y toward the thumb side, z dorsal. A finger's
flexion is a rotation about +y at its joints (Eq. 1's plane is the hand's x-z plane, flexion
toward -z, the palm); abduction rotates the whole digit about +z at its mount. The thumb
hangs from its CMC frame C0 (placed by `hand_layout.thumb_c0_rpy_deg`) through Eqs. 8-9.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from glove.kinematics import DigitPose, forward
from glove.params import DIGITS, FINGERS, GloveParams
from glove.thumb import cmc_frames

Transform = NDArray[np.float64]  # 4x4 homogeneous, mm

# Local frame of a thumb link relative to C3: x along the link, y along C3's z (the
# flexion axis), z = -y of C3 (the dorsal side, where the glove plate sits).
_THUMB_LOCAL = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])


def _tf(rot: NDArray[np.float64] | None = None, pos=(0.0, 0.0, 0.0)) -> Transform:
    t = np.eye(4)
    if rot is not None:
        t[:3, :3] = rot
    t[:3, 3] = pos
    return t


def _ry(a: float) -> NDArray[np.float64]:
    return Rotation.from_euler("y", a).as_matrix()


def _rz(a: float) -> NDArray[np.float64]:
    return Rotation.from_euler("z", a).as_matrix()


@dataclass(frozen=True)
class GlovePose:
    """Link transforms (hand frame, mm) and the joint angles that produced them."""

    links: dict[str, Transform]          # "<digit>_<proximal|middle|distal>", "<digit>_base"
    joints_rad: dict[str, tuple[float, float, float]]   # digit -> (mcp, pip, dip)
    valid: dict[str, bool]
    tips_mm: dict[str, NDArray[np.float64]]


def glove_pose(params: GloveParams, strokes_mm: dict[str, float], cmc_rad: float = 0.0,
               abduction_rad: dict[str, float] | None = None) -> GlovePose:
    """Pose every link for the given strokes (flagging, not raising, strokes out of range)."""
    abduction_rad = abduction_rad or {}
    links: dict[str, Transform] = {}
    joints: dict[str, tuple[float, float, float]] = {}
    valid: dict[str, bool] = {}
    tips: dict[str, NDArray[np.float64]] = {}
    for digit in DIGITS:
        link = params.digit(digit)
        pose: DigitPose = forward(link, params.joint_limits, [strokes_mm.get(digit, 0.0)],
                                  strict=False)
        mcp, pip, dip = float(pose.mcp_rad[0]), float(pose.pip_rad[0]), float(pose.dip_rad[0])
        joints[digit], valid[digit] = (mcp, pip, dip), bool(pose.valid[0])
        mount = params.mounts[digit]
        base = _tf(_rz(abduction_rad.get(digit, 0.0)), mount.mcp_mm)
        if digit in FINGERS:
            links[f"{digit}_base"] = base
            prox = base @ _tf(_ry(mcp))
            mid = prox @ _tf(_ry(pip), (link.l_p, 0.0, 0.0))
            dist = mid @ _tf(_ry(dip), (link.l_m or 0.0, 0.0, 0.0))
            links.update({f"{digit}_proximal": prox, f"{digit}_middle": mid,
                          f"{digit}_distal": dist})
        else:
            c0 = base @ _tf(Rotation.from_euler("xyz", params.thumb_c0_rpy_rad).as_matrix())
            fr = cmc_frames(params.thumb_cmc, float(np.clip(cmc_rad, *params.thumb_cmc.c1_range_rad)))
            c3 = c0 @ _tf(fr.rotations[3], fr.origins_mm[3])
            links["thumb_base"] = c0
            links["thumb_metacarpal"] = c3 @ _tf(_THUMB_LOCAL)
            prox = c3 @ _tf(_rz(mcp) @ _THUMB_LOCAL)
            dist = prox @ _tf(_ry(dip), (link.l_p, 0.0, 0.0))
            links.update({"thumb_proximal": prox, "thumb_distal": dist})
        tips[digit] = (links[f"{digit}_distal"] @ np.array([link.l_d, 0.0, 0.0, 1.0]))[:3]
    return GlovePose(links, joints, valid, tips)
