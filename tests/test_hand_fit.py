"""The hand identification's fit on sweeps made from its own model (fast, no emulator), as a
back-drivable and as a self-locking drive would report them.

A self-locking drive (the real 1000:1 gear and lead screw) carries the hand on its screw while
the glove opens, its motor reading next to nothing, and at each closing holds the nut still
until the motor pushes more than the hand: the fit must take each closing from where the nut
breaks away (`BREAKAWAY_MM`).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from scipy import signal

import glove.calibration_hand_fit as fit
from glove.calibration_hand_fit import (
    ESTIMATE_WORDS,
    REFERENCE_STIFFNESS,
    HandSweepRecord,
    SweepSegment,
    firmware_filter,
    fit_hand,
    joint_regressors,
    joint_rest,
)
from glove.params import default_params

SCALE = 0.5 / REFERENCE_STIFFNESS[0]   # a stiff hand: MCP 0.5 N·m/rad
DAMPING = 0.002                        # N·m·s/rad
GLOVE_FORCE_N = 0.5                    # the glove's friction, f tanh(v / v_s)
FRICTION_SPEED_M_S = 0.4e-3
DIGIT = "index"
LO_M, REACH_M = 0.1e-3, 0.9e-3         # the stiff hand's index reach (emulator: 0.89 mm)
LOCKED_S = 0.35                        # the nut stands this long into each closing
NOISE_N = 0.02                         # the reported force's noise (emulator: 0.02-0.06 N)


def _sweep(rate_hz: float, drive: str) -> tuple[np.ndarray, np.ndarray, list]:
    """Stroke (m), whether the screw carries the hand, and the segments (kind, speed mm/s,
    start s, stop s): close, hold, open, hold, six times at each of two speeds."""
    hold_n = int(1.2 * rate_hz)
    x, carried, segs, t = [LO_M] * hold_n, [False] * hold_n, [], hold_n / rate_hz
    for speed_mm_s in (0.3, 0.72):
        ramp_n = int((REACH_M - LO_M) / (speed_mm_s * 1e-3) * rate_hz)
        locked_n = int(LOCKED_S * rate_hz) if drive == "self-locking" else 0
        close = np.concatenate([np.full(locked_n, LO_M), np.linspace(LO_M, REACH_M, ramp_n)])
        for _ in range(6):
            for kind, path, by_screw in (("close", close, False),
                                         ("hold", np.full(hold_n, REACH_M), False),
                                         ("open", np.linspace(REACH_M, LO_M, ramp_n), True),
                                         ("hold", np.full(hold_n, LO_M), True)):
                segs.append((kind, 0.0 if kind == "hold" else speed_mm_s, t,
                             t + len(path) / rate_hz))
                x.extend(path)
                carried.extend([by_screw and drive == "self-locking"] * len(path))
                t += len(path) / rate_hz
    return np.asarray(x), np.asarray(carried), segs


def _record(drive: str, seed: int = 1, scale: float = SCALE,
            finger_rest_rad: tuple[float, float] = (0.0, 0.0)) -> HandSweepRecord:
    """The sweep's force as the firmware reports it: filtered at 100 Hz, sampled at 10 Hz;
    the hand's stiffness `scale` times the reference, its springs at rest at
    finger_rest_rad (MCP; PIP and DIP)."""
    params = default_params()
    rate = params.sensors.current_loop_hz
    x, carried, segs = _sweep(rate, drive)
    t = np.arange(len(x)) / rate
    v = np.gradient(x, 1.0 / rate)
    phi, psi = joint_regressors(params, DIGIT, x, joint_rest(DIGIT, finger_rest_rad))
    raw = (scale * phi @ np.asarray(REFERENCE_STIFFNESS) + DAMPING * psi * v
           + GLOVE_FORCE_N * np.tanh(v / FRICTION_SPEED_M_S))
    if drive == "self-locking":
        raw = np.where(carried, 0.0, raw)
        for kind, _, t0, _t1 in segs:   # the locked rotor's current rises to the hand's force
            if kind == "close":
                k = (t >= t0) & (t < t0 + LOCKED_S)
                raw[k] *= (t[k] - t0) / LOCKED_S
    every = int(round(rate / 10))
    idx = np.arange(0, len(t), every)
    force = signal.sosfilt(firmware_filter(params), raw)[idx]
    force += np.random.default_rng(seed).normal(0.0, NOISE_N, len(idx))
    ts = t[idx]
    segments = tuple(SweepSegment(DIGIT, kind, speed, int(np.searchsorted(ts, t0)),
                                  int(np.searchsorted(ts, t1)))
                     for kind, speed, t0, t1 in segs)
    return HandSweepRecord(
        digits=(DIGIT,), time_s=tuple(ts), stroke_m={DIGIT: tuple(x[idx])},
        speed_m_s={DIGIT: tuple(v[idx])}, force_n={DIGIT: tuple(force)},
        command_m={DIGIT: tuple(x[idx])}, segments=segments, reach_m={DIGIT: REACH_M},
        reach_limited_by={DIGIT: "force cap"})


def _fit(drive: str, seed: int) -> tuple[float, float]:
    """The digit's MCP error in the proportional fit (one digit cannot tell its joints apart,
    so the hand's separate model is not checked here) and the fit's rms residual (N)."""
    ident = fit_hand(default_params(), _record(drive, seed))
    mcp = ident.proportional["mcp"].value / (SCALE * REFERENCE_STIFFNESS[0]) - 1
    return mcp, ident.digits[0].rms_residual_n


@pytest.mark.parametrize("drive", ["back-drivable", "self-locking"])
@pytest.mark.parametrize("seed", [1, 2])
def test_a_stiff_digits_sweeps_give_its_stiffness_on_either_drive(drive, seed):
    mcp, rms = _fit(drive, seed)
    assert abs(mcp) < 0.03 and rms < 1.5 * NOISE_N, (mcp, rms)


def test_a_closing_fitted_from_its_command_misfits_a_self_locking_glove(monkeypatch):
    """Taken from the ramp's start, while the nut is still locked and the motor's current
    rises from the near 0 N it read while the screw held the hand open, the self-locking
    sweeps leave the fit a misfit of about three times the noise; the back-drivable ones,
    whose nut moves at once, are fitted the same either way."""
    monkeypatch.setattr(fit, "BREAKAWAY_MM", -1.0)
    mcp, rms = _fit("back-drivable", 1)
    assert abs(mcp) < 0.03 and rms < 1.5 * NOISE_N, (mcp, rms)
    _, rms = _fit("self-locking", 1)
    assert rms > 2.5 * NOISE_N, rms


def _with_closings_unmoved(rec: HandSweepRecord, n: int) -> HandSweepRecord:
    """The record with its first n closings' nut held where each started (a jam)."""
    x = np.array(rec.stroke_m[DIGIT])
    closes = [seg for seg in rec.segments if seg.kind == "close"][:n]
    for seg in closes:
        x[seg.start:seg.stop] = x[seg.start]
    return dataclasses.replace(rec, stroke_m={DIGIT: tuple(x)})


def test_closings_whose_nut_never_moved_are_left_out_and_said():
    rec = _record("back-drivable")
    n = sum(seg.kind == "close" for seg in rec.segments)
    ident = fit_hand(default_params(), _with_closings_unmoved(rec, 3))
    assert ident.status == "identified"
    assert any(f"index's nut did not move in 3 of its {n} closing sweeps" in w
               for w in ident.warnings), ident.warnings
    assert not fit_hand(default_params(), rec).warnings
    with pytest.raises(ValueError, match=f"index's nut did not move in any of its {n} closing"):
        fit_hand(default_params(), _with_closings_unmoved(rec, n))


def test_an_estimate_below_zero_no_hand_has_is_a_warning():
    """A force that falls as the digit closes (the patient pulled it closed) is no passive
    hand's: the stiffness comes out below zero, all of its interval, and the therapist reads
    so; the profile takes it as 0. NOTE: this was once seen on the emulator's stiff hand, the
    index swept alone at 1 mm/s, as a damping of -0.004 N·m·s/rad; the slower sweeps put that
    damping's interval around the truth."""
    ident = fit_hand(default_params(), _record("back-drivable", scale=-SCALE / 4))
    below = [k for k, e in ident.hand.items() if e.hi < 0]
    assert "mcp" in below, {k: (e.lo, e.hi) for k, e in ident.hand.items()}
    for k in below:
        assert any(f"the {ESTIMATE_WORDS[k]} came out below zero" in w
                   for w in ident.warnings), ident.warnings
    assert min(ident.profile_fields().values()) >= 0


def test_a_hand_resting_flexed_is_fitted_about_its_rest_angle():
    """Springs that rest flexed pull the closing digit along: fitted about full extension,
    a rest of 11° at the MCP and 6° at PIP and DIP reads the hand's stiffness 40 % low (0.2
    and 0.1 rad measured: -43 % moderate, -39 % stiff); about its given rest, within 2 %."""
    rest = (0.2, 0.1)
    for scale in (0.1 / REFERENCE_STIFFNESS[0], SCALE):
        rec = _record("back-drivable", 1, scale, rest)
        truth = scale * REFERENCE_STIFFNESS[0]
        given = fit_hand(default_params(), rec, finger_rest_rad=rest)
        assert given.proportional["mcp"].value == pytest.approx(truth, rel=0.02)
        assert given.profile_fields()["finger_mcp_rest_rad"] == 0.2
        assert given.profile_fields()["finger_ip_rest_rad"] == 0.1
        about_zero = fit_hand(default_params(), rec)
        assert about_zero.proportional["mcp"].value < 0.7 * truth


def test_a_rest_angle_out_of_range_is_refused_naming_it():
    rec = _record("back-drivable", 1)
    with pytest.raises(ValueError, match="finger_ip_rest_rad must be in"):
        fit_hand(default_params(), rec, finger_rest_rad=(0.2, -0.1))
    with pytest.raises(ValueError, match="finger_mcp_rest_rad must be in"):
        fit_hand(default_params(), rec, finger_rest_rad=(float("nan"), 0.1))
    with pytest.raises(ValueError, match="two angles"):
        fit_hand(default_params(), rec, finger_rest_rad=(0.2,))  # type: ignore[arg-type]
