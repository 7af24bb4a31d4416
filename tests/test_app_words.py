"""The therapist's words (app/words.py): every stop, digit and object in a plain sentence."""

from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import example, given
from hypothesis import strategies as st

from app.words import (
    RAW_IDENTIFIERS,
    actuator_label,
    actuator_words,
    beyond_glove_words,
    beyond_limits_words,
    grasp_need_words,
    may_not_hold_words,
    object_words,
    objects_beyond_glove_words,
    peak_force_words,
    result_stop_words,
    stiffness_value_words,
    stop_words,
)
from glove.device import ACTUATORS, ROTARY, STOP_FAULTS, Fault, GraspTask, Observation
from glove.params import default_params
from policy.holding_table import (
    STIFFNESS_TOLERANCE_NM_PER_RAD,
    TABLE_MCP_STIFFNESS_NM_PER_RAD,
    assess,
    load,
    table_hand,
)
from policy.runner import TrialResult
from policy.safety import (
    VIOLATION_KINDS,
    SafetyLimits,
    Violation,
    check_observation,
    finger_over_limit,
    measured_force_margin,
)
from sim.model import PatientProfile
from sim.objects import OBJECTS
from tests.browser_util import assert_plain_words


def test_every_object_and_digit_has_words():
    for name in OBJECTS:
        assert "_" not in object_words(name) and object_words(name)
    for i, name in enumerate(ACTUATORS):
        assert "_" not in actuator_words(i) and "_" not in actuator_label(name)
    assert "glue_jar" in RAW_IDENTIFIERS and "thumb_cmc" in RAW_IDENTIFIERS


finite = st.floats(-100.0, 100.0, allow_nan=False)


@given(kind=st.sampled_from(VIOLATION_KINDS),
       actuator=st.none() | st.integers(0, len(ACTUATORS) - 1),
       quantity=st.sampled_from(("", "force", "position")),
       value=st.none() | finite, limit=st.none() | finite,
       faults=st.integers(0, (1 << 9) - 1))
def test_every_stop_is_one_plain_sentence(kind, actuator, quantity, value, limit, faults):
    v = Violation(kind, "technical line: over_force index 9.1", actuator, quantity, value,
                  limit, faults)
    words = stop_words(v)
    assert_plain_words(words)
    assert words.endswith(".") and "nan" not in words.lower() and "None" not in words
    if actuator is not None and kind in ("over_force", "over_position", "bad_command"):
        assert actuator_words(actuator) in words


def test_a_measured_over_force_names_the_digit_and_both_forces(params):
    limits = SafetyLimits.for_device(params, (6.0, 6.0, 6.0, 6.0, 6.0, 0.2))
    force = [1.0] * len(ACTUATORS)
    force[1] = 6.0 * limits.measured_force_margin + 0.5
    obs = Observation(0.0, tuple([0.005] * ROTARY + [0.1]), tuple(force),
                      tuple([0.0] * len(ACTUATORS)), (0.0, 0.0))
    v = check_observation(obs, limits)
    assert v is not None and v.kind == "over_force"
    words = stop_words(v)
    assert words.startswith("The index finger pressed too hard")
    assert f"{force[1]:.2f} N against its limit of 6.00 N" in words


def test_a_stall_while_opening_says_what_happened():
    v = Violation("device_fault", "while opening, the glove reports STALL",
                  faults=int(Fault.STALL))
    assert "did not move" in stop_words(v)
    assert int(Fault.STALL) & int(STOP_FAULTS)


def test_a_digit_that_could_not_open_is_named_with_what_to_check():
    v = Violation("device_fault", "while opening, the glove reports STALL: middle could not "
                  "open", actuator=ACTUATORS.index("middle"), faults=int(Fault.STALL))
    words = stop_words(v)
    assert words.startswith("The middle finger could not open: a motor was driven but did not "
                            "move")
    assert "Check the patient's hand: the middle finger may still be partly closed" in words
    # A fault reported with it is said too; the thumb's rotation is a turn, not a closing.
    both = Violation("device_fault", "while opening", actuator=ROTARY,
                     faults=int(Fault.STALL | Fault.HEARTBEAT_TIMEOUT))
    words = stop_words(both)
    assert words.startswith("The thumb's rotation could not open")
    assert "also reported: the glove heard no command" in words
    assert words.endswith("the thumb may still be turned in towards the palm.")


def test_result_words_by_status():
    task = GraspTask("cylinder", "glue_jar", seed=0)

    def result(status: str, stop: Violation | None = None) -> TrialResult:
        return TrialResult(1, task, status, None, 0.0, None, 1.0, "raw_reason", stop)

    assert result_stop_words(result("completed")) == ""
    assert result_stop_words(result("stopped")) == "Stopped by the operator."
    rotary = Violation("over_position", "x", ROTARY, "position", math.radians(70),
                       math.radians(60))
    assert "70° against its limit of 60°" in result_stop_words(result("safety_stopped", rotary))
    for status in ("safety_stopped", "failed"):
        assert_plain_words(result_stop_words(result(status)))


@given(obj=st.sampled_from(tuple(OBJECTS)),
       fractions=st.lists(st.floats(0.05, 1.0), min_size=len(ACTUATORS),
                          max_size=len(ACTUATORS)))
def test_beyond_limits_is_one_plain_sentence_naming_the_digit(obj, fractions):
    dev = SafetyLimits.for_device(default_params()).force_max
    limits = tuple(f * m for f, m in zip(fractions, dev, strict=True))
    short = list(assess(load(), obj, PatientProfile(), limits, dev).shortfalls)
    said = beyond_limits_words(short)
    assert bool(said) == bool(short)
    if short:
        assert said.startswith("Beyond this patient's limits: ") and said.endswith(".")
        assert object_words(obj) in said
        assert any(actuator_words(ACTUATORS.index(s.actuator)) in said for s in short)
        assert_plain_words(said)


@example(obj="glue_jar", mcp=0.64, pip_scale=1.0, identified=False, fraction=1.0)
@example(obj="orange", mcp=0.03, pip_scale=1.0, identified=False, fraction=0.4)
@example(obj="glue_jar", mcp=0.64, pip_scale=1.01, identified=True, fraction=1.0)
@given(obj=st.sampled_from(tuple(OBJECTS)), mcp=st.floats(0.01, 1.0),
       pip_scale=st.floats(0.5, 3.0), identified=st.booleans(), fraction=st.floats(0.05, 1.0))
def test_beyond_the_glove_is_said_before_the_limits_and_names_the_hand(obj, mcp, pip_scale,
                                                                      identified, fraction):
    dev = SafetyLimits.for_device(default_params()).force_max
    base = table_hand(mcp)
    hand = PatientProfile(mcp, base.pip_stiffness_nm_per_rad * pip_scale,
                          base.dip_stiffness_nm_per_rad)
    need = assess(load(), obj, hand, tuple(fraction * m for m in dev), dev)
    said = grasp_need_words(need, identified)
    glove = beyond_glove_words(need, identified)
    assert bool(glove) == need.beyond_glove
    if need.beyond_glove:
        assert said == glove and not need.shortfalls
        assert said.startswith("Beyond the glove for this hand: ") and said.endswith(".")
        assert f"held the {object_words(obj)} in " in said
        table = stiffness_value_words(need.hand.mcp_stiffness_nm_per_rad)
        joints = (f"MCP {stiffness_value_words(mcp)}, PIP "
                  f"{stiffness_value_words(hand.pip_stiffness_nm_per_rad)}, DIP "
                  f"{stiffness_value_words(hand.dip_stiffness_nm_per_rad)} N·m/rad")
        assert joints in said
        # A hand stiffer than every measured one is not said to be matched by it.
        if need.read_stiffness_nm_per_rad > (max(TABLE_MCP_STIFFNESS_NM_PER_RAD)
                                             + STIFFNESS_TOLERANCE_NM_PER_RAD):
            assert f"on the stiffest hand measured, of MCP {table} N·m/rad, less stiff" in said
            assert "at least as stiff" not in said
        else:
            assert f"on a measured hand of MCP {table} N·m/rad, at least as stiff" in said
        assert ("this patient's (" in said) == identified
        assert ("the default hand (" in said) == (not identified)
        assert ("stiffness takes much of the glove's force" in said) == need.held_on_supple_hand
        assert_plain_words(said)
    else:
        n = need.object_need
        caution = may_not_hold_words(need, identified)
        assert bool(caution) == (n.held_at_max < n.episodes)
        assert said == " ".join(x for x in (caution, beyond_limits_words(list(need.shortfalls)))
                                if x)
        if caution:
            assert caution.startswith("May not hold: in simulation ")
            assert (f"held the {object_words(obj)} in {n.held_at_max} of {n.episodes} "
                    "grasps, on ") in caution
            assert ("this patient's" in caution) == identified
            assert_plain_words(caution)
    assert grasp_need_words(None, identified) == ""


@given(st.sets(st.sampled_from(tuple(OBJECTS))))
def test_the_objects_beyond_the_glove_are_named_or_said_to_be_all(objects):
    objs = sorted(objects)
    said = objects_beyond_glove_words(objs)
    assert bool(said) == bool(objs)
    if objs:
        assert said.startswith("Beyond the glove for this hand: ") and said.endswith(".")
        if set(objs) == set(OBJECTS):
            assert "every object" in said
        else:
            assert all(f"the {object_words(o)}" in said for o in objs)
            assert "every object" not in said
        assert_plain_words(said)


@given(st.floats(min_value=1e-6, max_value=10.0))
def test_a_stiffness_reads_in_two_significant_figures(value):
    words = stiffness_value_words(value)
    assert "e" not in words
    assert abs(float(words) - value) <= 0.05 * value
    assert len(words.lstrip("0.").replace(".", "").rstrip("0") or "0") <= 2


def test_a_supple_hand_is_not_rounded_away():
    # Fixed decimals once printed the default hand's MCP and its range as "0.03 (0.03 to 0.03)".
    lo, x, hi = (stiffness_value_words(v) for v in (0.0278, 0.0293, 0.0308))
    assert (lo, x, hi) == ("0.028", "0.029", "0.031")
    for bad in (math.nan, math.inf):
        try:
            stiffness_value_words(bad)
        except ValueError as exc:
            assert "stiffness" in str(exc)
        else:
            raise AssertionError(f"{bad} was accepted")


PARAMS = default_params()
MARGIN = measured_force_margin(PARAMS)   # 1.1 x 1.197: the current cap, the filter's ring


def test_a_finger_past_the_glove_margin_is_flagged():
    assert peak_force_words(18.0, 1.4, PARAMS) == (
        "peak force 18.00 N (**a finger read 40% over its limit**)")
    assert peak_force_words(9.0, math.inf, PARAMS) == (
        "peak force 9.00 N (**a finger pushed where its limit is 0 N**)")
    assert_plain_words(peak_force_words(8.0, 1.4, PARAMS))


def test_a_grasp_held_at_the_limit_is_not_an_alarm():
    # Every max-force preview read 13.07 N against 13.00 N, in bold: the firmware's current
    # cap and its force filter's overshoot put a grasp held at the limit there by design.
    words = peak_force_words(13.07, 13.07 / 13.0, PARAMS)
    assert words == ("peak force 13.07 N (a finger read 0.5% over its limit: the glove holds "
                     "a finger's force within 10% of its limit, and the reading runs up to "
                     "32% over as a grasp settles)")
    assert_plain_words(words)
    assert peak_force_words(12.99, 12.99 / 13.0, PARAMS) == "peak force 12.99 N"
    assert peak_force_words(0.0, 0.0, PARAMS) == "peak force 0.00 N"


@given(peak=st.floats(0.0, 40.0), over=st.floats(0.0, 3.0))
@example(peak=13.0, over=1.0)
@example(peak=13.0, over=MARGIN)
@example(peak=13.0, over=1.0000001)
def test_a_peak_is_flagged_exactly_when_past_the_margin(peak, over):
    words = peak_force_words(peak, over, PARAMS)
    assert ("**" in words) == (over > MARGIN)
    assert ("over its limit" in words) == (over > 1.0)
    assert "0.0%" not in words and "nan" not in words
    assert words.startswith(f"peak force {peak:.2f} N")


def _limits(finger_limits_n: tuple[float, ...]) -> SafetyLimits:
    dev = SafetyLimits.for_device(PARAMS)
    return SafetyLimits.for_device(PARAMS, (*finger_limits_n, dev.force_max[ROTARY]))


def test_each_finger_is_measured_against_its_own_limit():
    # A patient limited to 5 N on the index and 6.5 N elsewhere: 7 N on the index is 40 %
    # over its limit, though under the highest finger limit.
    limits = _limits((6.5, 5.0, 6.5, 6.5, 6.5))
    assert finger_over_limit((6.0, 7.0, 6.4, 0.0, 0.0, 0.3), limits) == pytest.approx(1.4)
    # Each against its own: 6 N of 6.5 and 4 N of 5 is 0.92, not 6 N of the lowest 5 N.
    assert finger_over_limit((6.0, 4.0, 0.0, 0.0, 0.0, 0.0),
                             _limits((6.5, 5.0, 6.5, 6.5, 6.5))) == pytest.approx(6.0 / 6.5)
    # The thumb's rotation (N·m) is not a finger force.
    assert finger_over_limit((0.0, 0.0, 0.0, 0.0, 0.0, 0.35), limits) == 0.0
    assert finger_over_limit((1.0, 0.0, 0.0, 0.0, 0.0, 0.0),
                             _limits((0.0, 5.0, 5.0, 5.0, 5.0))) == math.inf


def test_a_hand_resting_bent_is_told_the_table_simulated_straight_ones():
    dev = SafetyLimits.for_device(default_params()).force_max
    bent = dataclasses.replace(table_hand(0.64), finger_mcp_rest_rad=math.radians(20),
                               finger_ip_rest_rad=math.radians(10))
    cover = ("Those grasps were simulated on hands resting straight; this hand rests bent "
             "(MCP 20°, PIP and DIP 10°), which they did not cover.")
    said = grasp_need_words(assess(load(), "glue_jar", bent, dev, dev), True)
    assert said.startswith("Beyond the glove for this hand: ") and said.endswith(cover)
    straight = grasp_need_words(assess(load(), "glue_jar", table_hand(0.64), dev, dev), True)
    assert straight and "resting straight" not in straight
    assert objects_beyond_glove_words(["pen"], (math.radians(20), math.radians(10))
                                      ).endswith(cover)
    assert_plain_words(said)
