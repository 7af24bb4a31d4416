"""Hand-stiffness identification against the physics emulator with a known hand (issue 19):
`exoglove calibrate --glove emulator --procedure hand --hand truth.toml --json` recovers each
joint group's stiffness for a flaccid, a moderate and a stiff hand (17x apart), and a sweep
that meets a fault, or is cancelled, ends safely with the reason in its result.

Real parts: the physics emulator (MuJoCo hand, the firmware core and actuator model) behind a
pseudo-terminal, the SerialDevice, the command line. Each identification takes one to two
minutes of real time (the sweeps run at real time).
"""

from __future__ import annotations

import json
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import asdict
from pathlib import Path
from typing import Any

import pytest

from app.cli import main
from firmware.emulator_process import EmulatorConfig, EmulatorProcess
from glove.calibration_hand import (
    NOMINAL_TABLE_SCALE_SD,
    CallbackHandRig,
    HandPlan,
    HandProcedure,
    reach_summary,
)
from glove.calibration_steps import Phase, unattended_answer
from glove.device import Fault, Mode
from glove.params import default_params
from glove.serial_device import SerialConfig, SerialDevice
from sim.hand_profile import REFERENCE_HANDS, write_hand_profile
from sim.model import PatientProfile

TOLERANCE = 0.15   # issue 19: within 15 % of the truth (goal 10 %)

HANDS = {name: REFERENCE_HANDS[name] for name in ("flaccid", "moderate", "stiff")}
MCP_HEAVY = REFERENCE_HANDS["mcp-heavy"]
GROUPS = {"mcp": "mcp_stiffness_nm_per_rad", "pip": "pip_stiffness_nm_per_rad",
          "dip": "dip_stiffness_nm_per_rad"}


def _identify(tmp: Path, name: str, truth: PatientProfile) -> dict[str, Any]:
    """`exoglove calibrate --glove emulator --procedure hand --hand ... --json`, run as the
    user runs it (its own process and emulator): its JSON."""
    hand = write_hand_profile(tmp / f"{name}.toml", truth, comment=f"{name} hand")
    done = subprocess.run([sys.executable, "-m", "app.cli", "calibrate", "--glove", "emulator",
                           "--procedure", "hand", "--hand", str(hand), "--db",
                           str(tmp / "s.db"), "--json"],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    res: dict[str, Any] = json.loads(done.stdout)
    return res


ALL_HANDS = {**HANDS, "mcp-heavy": MCP_HEAVY}


@pytest.fixture(scope="module")
def identified(tmp_path_factory: pytest.TempPathFactory) -> Callable[[str], dict[str, Any]]:
    """One identification per hand (one to two minutes of real time each: the sweeps are
    slow by design), two at a time (each is its own emulator, mostly waiting on the sweep's
    real time), shared by the tests that check them."""
    with ThreadPoolExecutor(max_workers=2) as pool:
        futures = {name: pool.submit(_identify, tmp_path_factory.mktemp(name), name, truth)
                   for name, truth in ALL_HANDS.items()}
        done = {name: f.result() for name, f in futures.items()}
    return done.__getitem__


def _lines(name: str, truth: PatientProfile, est: dict[str, Any]) -> list[str]:
    return [f"{name} {g}: {est[g]['value']:.4g} [{est[g]['lo']:.4g}, {est[g]['hi']:.4g}] "
            f"truth {getattr(truth, f):.4g} ({est[g]['value'] / getattr(truth, f) - 1:+.1%})"
            for g, f in GROUPS.items()]


@pytest.mark.parametrize("name", list(HANDS))
def test_calibrate_hand_recovers_each_joint_groups_stiffness(name, identified):
    truth = HANDS[name]
    res = identified(name)
    assert res["status"] == "identified" and res["model"] in ("proportional", "separate")
    est = res["estimates"]
    lines = _lines(name, truth, est)
    ident = res["identification"]
    d = est["damping"]
    lines.append(f"{name} damping: {d['value']:.4g} [{d['lo']:.4g}, {d['hi']:.4g}] truth "
                 f"{truth.joint_damping_nms_per_rad:.4g}")
    lines.append(f"{name}: {res['model']} model (proportion p "
                 f"{ident['proportion_p_value']:.3g}); " + ", ".join(
                     f"{g['digit']} {g['stiffness']['mcp']['value']:.4g} (reach "
                     f"{g['reach_mm']:.2f} mm, {g['reach_limited_by']})"
                     for g in ident["digits"]) + f"; warnings {ident['warnings']}")
    print("\n".join(lines))
    for group, field in GROUPS.items():
        assert abs(est[group]["value"] / getattr(truth, field) - 1) <= TOLERANCE, \
            "\n".join(lines)


@pytest.mark.parametrize("name", list(HANDS))
def test_each_hands_result_is_complete_and_within_the_glove(name, identified):
    """Every digit swept, each reach ended by the force cap or the sweep range, the intervals
    around their estimates and widened by the force table's scale, no warning on an empty
    hand, and no digit's force above the cap POSITION's current limit leaves room for."""
    res = identified(name)
    ident = res["identification"]
    for group in GROUPS:
        e = res["estimates"][group]
        assert e["lo"] < e["value"] < e["hi"], (group, e)
    assert len(ident["digits"]) == 5 and ident["force_scale_rel_sd"] > 0
    assert all(g["reach_limited_by"] in ("force cap", "stroke range") for g in ident["digits"])
    assert ident["warnings"] == [], ident["warnings"]
    p = default_params()
    limit_n = p.actuators.position_force_share * p.actuators.linear_force_max_n
    for g in ident["digits"]:
        assert max(g["plot_measured_n"]) < limit_n, (g["digit"], max(g["plot_measured_n"]))


def test_a_hand_out_of_the_reference_proportion_is_told_apart(identified):
    """The proportional model must not decide the answer: an MCP-heavy hand (PIP and DIP a
    fifth of MCP, not two and one thirds) rejects the reference proportion and gets the
    separate model, MCP and PIP within the tolerance; its DIP, which the couplings hide
    behind the PIP, only within its (wide) interval."""
    truth = MCP_HEAVY
    res = identified("mcp-heavy")
    est = res["estimates"]
    lines = _lines("mcp-heavy", truth, est)
    print("\n".join(lines), "p", res["identification"]["proportion_p_value"])
    assert res["model"] == "separate", lines
    for group in ("mcp", "pip"):
        assert abs(est[group]["value"] / getattr(truth, GROUPS[group]) - 1) <= TOLERANCE, lines
    assert est["dip"]["lo"] <= truth.dip_stiffness_nm_per_rad <= est["dip"]["hi"], lines


def test_the_emulator_command_runs_with_a_patients_hand(tmp_path, capsys):
    hand = write_hand_profile(tmp_path / "stiff.toml", HANDS["stiff"])
    argv = ["emulator", "--object", "glue_jar", "--hand", str(hand), "--link", "",
            "--duration-s", "1"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert f"the hand of {hand}" in out
    assert "stiffness" not in out     # the hand is the plant's secret, not the wire's


@pytest.fixture(scope="module")
def emulated_glove():
    """A physics emulator with the stiff hand and its object out of the hand."""
    import tempfile
    from pathlib import Path

    with tempfile.TemporaryDirectory() as tmp:
        hand = write_hand_profile(Path(tmp) / "stiff.toml", HANDS["stiff"])
        emu = EmulatorProcess(EmulatorConfig(object="glue_jar", hand=hand))
        port = emu.start()
        try:
            with SerialDevice(SerialConfig(port, kind="emulator")) as dev:
                yield emu, dev
        finally:
            emu.stop()


def _run_in_thread(proc: HandProcedure) -> threading.Thread:
    def run() -> None:
        while not proc.state.finished:
            s = proc.state
            proc.advance(unattended_answer(s.expects))

    th = threading.Thread(target=run, daemon=True)
    th.start()
    return th


def _wait_samples(proc: HandProcedure, n: int, timeout_s: float = 30.0) -> None:
    deadline = time.monotonic() + timeout_s
    while proc.state.n_fit < n and not proc.state.finished:
        assert time.monotonic() < deadline, f"no {n} samples in {timeout_s} s"
        time.sleep(0.05)


def _released(dev: SerialDevice) -> bool:
    """Every actuator off or opening (the firmware's own telemetry, after the stop)."""
    time.sleep(3 * dev.control_period_s)        # telemetry keeps coming while disarmed
    return all(Mode(m) in (Mode.OFF, Mode.RELEASE) for m in dev.telemetry.mode)


def test_a_sweep_that_meets_a_jam_ends_safely_with_the_reason(emulated_glove):
    emu, dev = emulated_glove
    proc = HandProcedure(dev, CallbackHandRig(emu.clear), HandPlan(digits=("index",)))
    th = _run_in_thread(proc)
    _wait_samples(proc, 8)
    emu.jam(1)                                  # the index lead screw seizes mid-probe
    th.join(timeout=30.0)
    try:
        assert proc.state.phase is Phase.FAILED
        res = proc.result()
        print("jammed index:", res.reason)
        assert res.status == "failed" and res.reason == proc.state.message
        assert ("index" in res.reason) or (res.faults & Fault.STALL)
        assert res.to_dict()["reason"] == res.reason
        assert _released(dev)
    finally:
        emu.jam(1, jammed=False)


@pytest.mark.xfail(strict=True, reason=(
    "known gap: under POSITION's current limit the probe stops at 2.9 N, where an object left "
    "in a flaccid hand is hardly pressed; the sweep completes with no warning and a wrong "
    "DIP (measured: separate model, p 4e-05, DIP -69 %, residuals 0.033-0.038 N under the "
    "0.1 N misfit floor). Needs a detector of a hard contact within the sweep."))
def test_a_sweep_that_meets_an_object_left_in_the_hand_ends_safely(tmp_path):
    """Nobody took the glue jar out of the (flaccid) hand: the digits close onto it, a hard
    stop within their sweep. Either the sweep ends on the glove's fault (the supervisor's
    STALL, pressing the jar), with the reason, or it completes and the identification says
    which digits' forces do not follow a passive hand: never a quiet wrong answer."""
    hand = write_hand_profile(tmp_path / "flaccid.toml", HANDS["flaccid"])
    with EmulatorProcess(EmulatorConfig(object="glue_jar", hand=hand)) as emu, \
            SerialDevice(SerialConfig(emu.port, kind="emulator")) as dev:
        proc = HandProcedure(dev, CallbackHandRig(None))   # the set-up leaves the jar
        _run_in_thread(proc).join(timeout=120.0)
        res = proc.result()
        print("object left in the hand:", proc.state.phase, res.reason, res.warnings)
        if res.status == "identified":
            print(res.summary(), f"(proportion p {res.proportion_p_value:.3g})")
            print(reach_summary(res))
        if proc.state.phase is Phase.FAILED:
            assert res.status == "failed" and res.reason
            assert res.faults & Fault.STALL or "hard stop" in res.reason
        else:
            assert proc.state.phase is Phase.DONE, proc.state
            assert res.warnings and "passive hand" in res.warnings[0]
        assert _released(dev)


def test_cancel_stops_the_sweep_at_once_and_opens_the_glove(emulated_glove):
    emu, dev = emulated_glove
    proc = HandProcedure(dev, CallbackHandRig(emu.clear), HandPlan(digits=("middle", "ring")))
    th = _run_in_thread(proc)
    _wait_samples(proc, 8)
    n_before = proc.state.n_fit
    proc.cancel()
    th.join(timeout=10.0)
    assert not th.is_alive()
    assert proc.state.phase is Phase.CANCELLED and proc.result().status == "cancelled"
    # It stopped within a telemetry period or two of the request, not at the end of a sweep.
    assert len(proc.record.time_s) <= n_before + 3
    assert _released(dev)


@pytest.mark.parametrize("limit_n, cap_n, abort_n", [(2.0, 2.0, 2.5), (4.0, None, 5.0),
                                                     (7.0, None, 8.75), (13.0, None, None)])
def test_the_abort_level_follows_the_patients_limit_at_any_limit(limit_n, cap_n, abort_n):
    """1.25 x the patient's lowest limit ends the sweep wherever that is below the plan's own
    abort (9.1 N); before, only a limit below the probe's cap (2.9 N) lowered it, so a patient
    limited to 4 N could be pressed to 9.1 N."""
    from sim.device import SimDevice

    dev = SimDevice()
    try:
        proc = HandProcedure(dev, CallbackHandRig(None),
                             patient_force_max=(limit_n,) * 5 + (0.35,))
        plan = HandProcedure(dev, CallbackHandRig(None))
        assert proc.cap_n == pytest.approx(cap_n if cap_n is not None else plan.cap_n)
        assert proc.abort_n == pytest.approx(abort_n if abort_n is not None else plan.abort_n)
        assert proc.abort_n > proc.cap_n
    finally:
        dev.close()


@pytest.mark.parametrize("name", ["flaccid", "stiff"])
def test_identification_on_a_self_locking_glove(tmp_path, name):
    """The real gear does not back-drive (`SimCfg.drive`): the same sweeps and fit on a
    physics emulator whose drive is self-locking recover the hand's MCP within the tolerance,
    and warn of nothing. NOTE: with the sweeps at 1 mm/s at the slowest and each closing fitted
    from its ramp's start, the stiff hand's MCP came out 21 % low (`HandPlan.min_speed_mm_s`,
    `calibration_hand_fit.BREAKAWAY_MM`)."""
    truth = HANDS[name]
    hand = write_hand_profile(tmp_path / f"{name}.toml", truth)
    cfg = EmulatorConfig(object="glue_jar", hand=hand, drive="self-locking")
    with EmulatorProcess(cfg) as emu, SerialDevice(SerialConfig(emu.port, kind="emulator")) as dev:
        proc = HandProcedure(dev, CallbackHandRig(emu.clear),
                             force_scale_rel_sd=NOMINAL_TABLE_SCALE_SD)
        _run_in_thread(proc).join(timeout=300.0)
        res = proc.result()
        assert proc.state.phase is Phase.DONE and res.status == "identified", res.reason
        lines = _lines(name, truth, {k: asdict(e) for k, e in res.hand.items()})
        print(f"self-locking drive, {res.model} model:", "; ".join(lines))
        mcp = res.hand["mcp"].value
        assert abs(mcp / truth.mcp_stiffness_nm_per_rad - 1) <= TOLERANCE, "; ".join(lines)
        assert res.warnings == (), res.warnings


def test_the_procedure_asks_how_the_fingers_rest_before_the_glove_goes_on():
    """The first two steps take the rest angles (degrees, 0-90, suggesting the one given);
    the answer is the rest the result keeps, here on a run cancelled at the set-up."""
    import math

    from sim.device import SimDevice

    dev = SimDevice()
    proc = HandProcedure(dev, CallbackHandRig(), finger_rest_rad=(math.radians(15), 0.0))
    s = proc.state
    assert (s.phase, s.title, s.step_index) == (Phase.SETUP, "How the fingers rest: knuckles", 1)
    assert (s.expects.unit, s.expects.lo, s.expects.hi, s.expects.suggested) == (
        "deg", 0.0, 90.0, 15.0)
    with pytest.raises(ValueError, match=r"within \[0.0, 90.0\] deg, got 95"):
        proc.advance(95.0)
    assert proc.state is s                      # refused: the step stands
    proc.advance(20.0)
    assert proc.state.title == "How the fingers rest: middle and end joints"
    assert proc.state.expects.suggested == 0.0
    proc.advance(10.0)
    assert proc.state.title == "Relaxed hand in the glove"
    proc.cancel()
    res = proc.result()
    assert res.status == "cancelled"
    assert res.finger_rest_rad == pytest.approx((math.radians(20), math.radians(10)))
    dev.close()
