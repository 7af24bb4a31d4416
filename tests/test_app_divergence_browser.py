"""The glove against its simulation (issue 19), in the app and in real Chromium.

After a grasp on the emulated glove the app replays the trial's commands in the simulation
on the patient's identified hand and stores, per digit, how far the glove's measured stroke
and force departed. Two clinic days on one database:

- day 1: the emulated glove's hand (its hidden truth, `--emulator-hand`) is the stiff hand
  the patient was identified with, the identification 8 % off as the procedure may be
  (`tests/test_hand_identification.py` measures it within 15 %): the difference is small;
- day 2: the patient's hand has changed since (the emulated glove now holds the default,
  supple hand) and nobody identified it again: the difference is large.

The Review tab shows a day-2 trial beside its replay (stroke and force plots, the table per
digit) and both days in the trend, and takes the therapist's verdict on day 1's trial, a
session later. Screenshots in test-artifacts/."""

from __future__ import annotations

import pytest

from app import requests as rq
from glove.params import DIGITS
from tests.browser_util import OPERATORS, assert_page_plain, choose, open_app, wait_until
from tests.drill_util import (
    EMULATOR_ID,
    PATIENT,
    connect_glove,
    make_app,
    prepare_patient_and_calibration,
    wait_trial_ended,
)
from tests.test_hand_store import identified

pytestmark = [pytest.mark.browser, pytest.mark.slow]

STIFF_TOML = """\
mcp_stiffness_nm_per_rad = 0.5
pip_stiffness_nm_per_rad = 0.3333333
dip_stiffness_nm_per_rad = 0.1666667
joint_damping_nms_per_rad = 0.002
"""


def _glove_trial(app) -> int:
    connect_glove(app, "emulator")
    app.submit(rq.RunOnGlove(client_id=-1, grasp="cylinder", object_name="glue_jar",
                             confirmed=True))
    wait_until(lambda: app.state.trial.source == "glove", timeout_s=20,
               what=f"glove trial running ({app.state.message})")
    trial_id = app.state.trial.trial_id
    wait_trial_ended(app, timeout_s=60)
    wait_until(lambda: app.store.trial_divergence(trial_id) is not None, timeout_s=30,
               what="the trial compared with its simulation")
    return trial_id


def _largest_stroke_mm(app, trial_id: int) -> float:
    d = app.store.trial_divergence(trial_id)
    assert d is not None
    return 1e3 * max(d.position_rms[:len(DIGITS)])


def test_a_changed_hand_shows_as_a_large_difference_from_the_simulation(
        tmp_path, chromium, artifacts_dir):
    stiff = tmp_path / "stiff.toml"
    stiff.write_text(STIFF_TOML)
    db = str(tmp_path / "sessions.db")
    day1 = make_app(tmp_path / "day1", db_path=db, emulator_hand=str(stiff),
                    glove_trial_duration_s=8.0, operator="dr-day1")
    try:
        prepare_patient_and_calibration(day1)
        hand = day1.store.add_hand_identification(PATIENT, EMULATOR_ID, identified(0.54),
                                                  operator="dr-day1")
        same = _glove_trial(day1)
        d1 = day1.store.trial_divergence(same)
        assert d1 is not None and d1.hand_id == hand.id
    finally:
        day1.stop()

    day2 = make_app(tmp_path / "day2", db_path=db, glove_trial_duration_s=8.0,
                    operator="dr-day2")
    try:
        day2.submit(rq.SelectPatient(client_id=-1, code=PATIENT))
        assert day2.wait_idle() and day2.state.patient == PATIENT
        changed = _glove_trial(day2)
        small, large = _largest_stroke_mm(day2, same), _largest_stroke_mm(day2, changed)
        # Measured here: 0.2-0.3 mm on the identified hand, 3-7 mm on the changed one.
        assert small < 1.0 and large > 5 * small and large > 2.0, (small, large)
        trend = day2.store.divergence_trend(PATIENT)
        assert [p.n_trials for p in trend] == [1, 1]

        page = open_app(chromium, day2.port, width=1200, height=1500)
        wait_until(lambda: len(day2.views) == 1, what="the browser's view")
        page.get_by_role("tab", name="Review").click()
        page.get_by_text("Glove against its simulation").first.wait_for(timeout=15_000)
        label = next(k for k, v in next(iter(day2.views.values()))._trial_ids.items()
                     if v == changed)
        choose(page, "Trial", label)
        page.get_by_role("button", name="Show trial").click()
        page.get_by_text("The glove against its simulation: the same commands").wait_for(
            timeout=30_000)
        page.get_by_text(f"{PATIENT}'s identified hand").first.wait_for(timeout=10_000)
        page.get_by_text("Stroke: glove (solid) against simulation (dashed)").wait_for()
        page.get_by_text("Largest stroke difference").scroll_into_view_if_needed()
        page.screenshot(path=str(artifacts_dir / "divergence_1_changed_hand.png"))
        assert_page_plain(page)
        view = next(iter(day2.views.values()))
        assert view.comparison_folder.visible and all(
            p.visible for p in view.comparison_plots.values())
        page.get_by_text("mean per session").scroll_into_view_if_needed()
        page.screenshot(path=str(artifacts_dir / "divergence_2_trend.png"))

        # Any glove trial can be judged later from the Review tab, here day 1's.
        older = next(k for k, v in view._trial_ids.items() if v == same)
        choose(page, "Trial", older)
        page.get_by_role("button", name="Show trial").click()
        page.get_by_text("No verdict on this trial yet.").wait_for(timeout=30_000)
        choose(page, "Verdict: the object was", "Partly held")
        choose(page, "Verdict: fatigue (0-10)", "3")
        page.get_by_role("button", name="Verdict: save verdict").click()
        page.get_by_text(f"Your verdict: partly held, fatigue 3/10 ({OPERATORS['engineer'][0]}").wait_for(
            timeout=10_000)
        verdict = day2.store.verdict(same)
        assert verdict is not None and (verdict.outcome, verdict.fatigue, verdict.judged_by) \
            == ("partly", 3, OPERATORS["engineer"][0])
        assert day2.store.verdict(changed) is None
        page.get_by_text("Your verdict: partly held").scroll_into_view_if_needed()
        page.screenshot(path=str(artifacts_dir / "divergence_3_older_trial_judged.png"))
        assert_page_plain(page)
        page.close()
    finally:
        day2.stop()
