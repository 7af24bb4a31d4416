"""Patient limits without a browser: which typed limits are refused, in which words, and
the new-patient defaults."""

from __future__ import annotations

import math

import pytest

from app.patient_limits import limit_problems, new_patient_limits


def test_in_range_limits_pass_and_new_patients_start_at_half(params):
    assert new_patient_limits(params) == (6.5, 6.5, 6.5, 6.5, 6.5, 0.175)
    assert limit_problems(new_patient_limits(params), params) == []
    assert limit_problems((6.5, 6.5, 6.5, 6.5, 6.5, 0.175), params) == []


@pytest.mark.parametrize(("i", "value", "words"), [
    (1, 20.0, "Index limit (N): 20 is above the glove's maximum of 13 N; type at most 13"),
    (3, -3.0, "Ring limit (N): -3 is not above 0; type a limit above 0 and at most 13 N"),
    (0, 0.0, "Thumb limit (N): 0 is not above 0"),
    (5, 0.5, "Thumb base (CMC) limit (N·m): 0.5 is above the glove's maximum of 0.35 N·m"),
    (2, math.nan, "Middle limit (N): type a number between 0 and 13 N"),
    (4, math.inf, "Little limit (N): type a number between 0 and 13 N"),
])
def test_out_of_range_limits_are_refused_by_name(params, i, value, words):
    typed = list(new_patient_limits(params))
    typed[i] = value
    problems = limit_problems(typed, params)
    assert len(problems) == 1 and problems[0].startswith(words), problems


def test_wrong_count_or_type_is_refused(params):
    assert limit_problems((6.5,) * 5, params)[0].startswith("6 limits are needed")
    typed: list[object] = list(new_patient_limits(params))
    typed[1] = "9"
    assert limit_problems(typed, params)[0].startswith("Index limit (N): type a number")
