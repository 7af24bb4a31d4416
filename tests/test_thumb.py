"""Thumb CMC chain (Eqs. 8-9) against rotations computed by hand."""

from __future__ import annotations

import math

import numpy as np
import pytest

from glove.thumb import cmc_frames, frame_rotation, rot_x, rot_y, rot_z, thumb_forward

pytestmark = pytest.mark.numerics   # also run on another FP path: tests/fp_paths.py


def test_principal_rotations_by_hand():
    c, s = math.cos(0.3), math.sin(0.3)
    assert np.allclose(rot_z(0.3) @ [1, 0, 0], [c, s, 0])
    assert np.allclose(rot_y(0.3) @ [0, 0, 1], [s, 0, c])
    assert np.allclose(rot_x(0.3) @ [0, 1, 0], [0, c, s])
    assert np.allclose(frame_rotation((0.0, 0.0, math.pi / 2), 0.0) @ [1, 0, 0], [0, 1, 0])


def test_cmc_chain_matches_hand_computation(params):
    cmc = params.thumb_cmc
    th1, th2 = math.radians(20.0), math.radians(5.0)
    fr = cmc_frames(cmc, th1, th2)
    bx, by, bz = cmc.beta_c1_rad
    r1 = rot_z(bz) @ rot_y(by) @ rot_x(bx) @ rot_z(th1)       # Eq. 8, j = 1, R_C0 = I
    bx, by, bz = cmc.beta_c2_rad
    r2 = r1 @ rot_z(bz) @ rot_y(by) @ rot_x(bx) @ rot_z(th2)  # Eq. 8, j = 2
    p1 = np.array(cmc.p_c0_c1_mm)                               # Eq. 9, p_C0 = 0
    p2 = r1 @ np.array(cmc.p_c1_c2_mm) + p1
    p3 = r2 @ np.array([cmc.l_c2_c3_mm, 0, 0]) + p2
    assert np.allclose(fr.rotations[1], r1) and np.allclose(fr.rotations[2], r2)
    assert np.allclose(fr.origins_mm[1], p1) and np.allclose(fr.origins_mm[3], p3)
    # Table 2 numbers, spelled out for theta = 0: p_C1 is the printed offset.
    assert np.allclose(cmc_frames(cmc, 0.0).origins_mm[1], [-14.8, 10.1, 16.3])
    for r in fr.rotations:
        assert np.allclose(r @ r.T, np.eye(3)) and math.isclose(np.linalg.det(r), 1.0)


def test_thumb_tip_and_planar_linkage(params):
    pose = thumb_forward(params, math.radians(15.0), [0.0, 8.0])
    # At zero stroke the tip lies l_p + l_d along C3's x axis.
    link = params.digit("thumb")
    x3 = pose.frames.rotations[3][:, 0]
    assert np.allclose(pose.tip_mm[0], pose.mcp_mm + (link.l_p + link.l_d) * x3)
    # The distance MCP->IP is the proximal length in every pose.
    assert np.allclose(np.linalg.norm(pose.ip_mm - pose.mcp_mm, axis=1), link.l_p)
    # Flexion moves the tip inside C3's x-y plane (the linkage is planar).
    z3 = pose.frames.rotations[3][:, 2]
    assert abs((pose.tip_mm[1] - pose.mcp_mm) @ z3) < 1e-9


def test_cmc_out_of_range_refused(params):
    with pytest.raises(ValueError, match="theta_c1"):
        cmc_frames(params.thumb_cmc, math.radians(170.0))
