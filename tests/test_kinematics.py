"""RCHM finger kinematics: closed form against loop closure, coupling, Eq. 1, R(p), validity."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from glove import loop_closure
from glove.kinematics import (
    KinematicsRangeError,
    force_ratio,
    forward,
    stroke_for_mcp,
    stroke_range,
    tip_velocity_mm_per_mm,
)
from glove.params import DIGITS, FINGERS
from glove.slider_crank import AssemblyError, SliderCrank

pytestmark = pytest.mark.numerics   # also run on another FP path: tests/fp_paths.py


@pytest.mark.parametrize("digit", DIGITS)
def test_closed_form_matches_loop_closure(params, digit):
    link = params.digit(digit)
    rng = stroke_range(link, params.joint_limits)
    strokes = np.linspace(rng.min_mm, rng.max_mm, 41)
    pose = forward(link, params.joint_limits, strokes)
    for i, x in enumerate(strokes):
        angles = loop_closure.solve_digit(link, float(x))
        tip = loop_closure.fingertip_mm(link, angles)
        assert np.max(np.abs(tip - pose.tip_mm[i])) < 1e-6            # mm
        got = (pose.mcp_rad[i], pose.pip_rad[i], pose.dip_rad[i])
        # Rack travel agreement, in mm, through the numerically solved angles.
        assert np.allclose(got, angles, atol=1e-9)


@pytest.mark.parametrize("digit", DIGITS)
def test_coupled_flexion_monotonic_and_inside_eqs_11_13(params, digit):
    link = params.digit(digit)
    lim = params.joint_limits
    rng = stroke_range(link, lim)
    assert rng.max_mm > 10.0  # a usable stroke for a lead screw of this size
    pose = forward(link, lim, np.linspace(0.0, rng.max_mm, 400))
    for name, a, (lo, hi) in (("mcp", pose.mcp_rad, lim.mcp_rad), ("pip", pose.pip_rad,
                              lim.pip_rad), ("dip", pose.dip_rad, lim.dip_rad)):
        assert np.all(a >= lo - 1e-9) and np.all(a <= hi + 1e-9), name
        if digit == "thumb" and name == "pip":
            assert np.all(a == 0.0)
            continue
        assert np.all(np.diff(a) > 0.0), f"{name} not strictly increasing"
    # Coupled: every joint moves with the one actuator.
    assert pose.mcp_rad[-1] > 0.5 and pose.dip_rad[-1] > 1.0


def test_eq1_fingertip(params):
    link = params.digit("index")
    pose = forward(link, params.joint_limits, [0.0])
    assert np.allclose(pose.tip_mm[0], [link.l_p + link.l_m + link.l_d, 0.0])
    x = 9.0
    p = forward(link, params.joint_limits, [x])
    t1, t2, t3 = p.mcp_rad[0], p.pip_rad[0], p.dip_rad[0]
    hand = (link.l_p * complex(math.cos(t1), math.sin(t1))
            + link.l_m * complex(math.cos(t1 + t2), math.sin(t1 + t2))
            + link.l_d * complex(math.cos(t1 + t2 + t3), math.sin(t1 + t2 + t3)))
    assert np.allclose(p.tip_mm[0], [hand.real, hand.imag], atol=1e-12)


@pytest.mark.parametrize("digit", FINGERS)
def test_inverse_stroke_for_mcp(params, digit):
    link = params.digit(digit)
    rng = stroke_range(link, params.joint_limits)
    mcp = np.linspace(0.0, rng.mcp_max_rad, 25)
    strokes = stroke_for_mcp(link, params.joint_limits, mcp)
    assert np.allclose(forward(link, params.joint_limits, strokes).mcp_rad, mcp, atol=1e-10)
    with pytest.raises(KinematicsRangeError, match="MCP angle"):
        stroke_for_mcp(link, params.joint_limits, [rng.mcp_max_rad + 0.1])


def test_force_ratio_matches_virtual_work_by_finite_difference(params):
    link = params.digit("middle")
    lim = params.joint_limits
    for x in (2.0, 7.0, 12.0):
        h = 1e-5
        dp = (forward(link, lim, [x + h]).tip_mm[0] - forward(link, lim, [x - h]).tip_mm[0]) / (2 * h)
        assert np.allclose(tip_velocity_mm_per_mm(link, forward(link, lim, [x]))[0], dp,
                           rtol=1e-5)
        assert math.isclose(force_ratio(link, lim, [x])[0], 1.0 / np.linalg.norm(dp), rel_tol=1e-5)
    # Paper Sec. 3.1: ~13.5 N at the actuator gives a few newtons at the fingertip.
    r = force_ratio(link, lim, np.linspace(0.5, 14.0, 20))
    assert np.all((r > 0.03) & (r < 0.4))


def test_invalid_strokes_raise_or_flag_never_nan(params):
    link = params.digit("index")
    lim = params.joint_limits
    with pytest.raises(KinematicsRangeError, match="outside the valid range"):
        forward(link, lim, [30.0])
    pose = forward(link, lim, [-1.0, 5.0, 30.0, float("nan"), float("inf")], strict=False)
    assert pose.valid.tolist() == [False, True, False, False, False]
    for a in (pose.mcp_rad, pose.pip_rad, pose.dip_rad, pose.tip_mm):
        assert np.all(np.isfinite(a))


def test_connector_too_short_is_reported():
    chain = SliderCrank(h_mm=16.0, l_mm=3.0, alpha_rad=math.radians(10))
    with pytest.raises(AssemblyError, match="too short"):
        chain.slider_mm([0.0, 0.5])
    assert not chain.assembles(0.0)


@settings(max_examples=60, deadline=None)
@given(h=st.floats(8.0, 20.0), l_=st.floats(8.0, 30.0), alpha=st.floats(0.1, 1.0),
       frac=st.floats(0.0, 1.0))
def test_slider_crank_inverse_round_trip(h, l_, alpha, frac):
    chain = SliderCrank(h, l_, alpha)
    thetas = np.linspace(0.0, 1.6, 200)
    ok = chain.assembles(thetas)
    if not ok[0]:
        return
    # Stay on the monotonic branch from extension.
    mono = np.cumprod(ok & (chain.ddisp_dtheta_mm(np.where(ok, thetas, 0.0)) > 0)).astype(bool)
    theta = float(thetas[mono][-1]) * frac
    d = chain.displacement_mm(theta)
    assert math.isclose(float(chain.angle_rad(d)), theta, abs_tol=1e-7)
