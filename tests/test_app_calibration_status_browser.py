"""Calibration status in real Chromium: true in the top bar and the Glove tab at once.

The clinic's glove already has its thumb torque calibrated (the real procedure, run with
`exoglove calibrate` on the emulator); the therapist connects it, runs the actuator force
procedure in the Glove tab and saves it. Before the save both places must say what is
saved and what is still needed (not "none"); right after "Saved and applied." both must say
the glove is calibrated and ready, without a second procedure or a reconnect, and a browser
opened afterwards must say the same. Screenshots land in test-artifacts/.
"""

from __future__ import annotations

import time

import pytest

from app import requests as rq
from app.config import AppConfig
from app.wiring import build_app
from tests.browser_util import assert_page_plain, choose, open_app, wait_until, with_operators

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture()
def app(torque_calibrated_db, tmp_path):
    a = with_operators(build_app(AppConfig(port=8340, db_path=str(torque_calibrated_db),
                                           policy_path="scripted", export_dir=str(tmp_path / "exports"))
                                 )).start()
    yield a
    a.stop()


def _run_force_procedure(page, app) -> None:
    """The actuator force procedure on the middle finger, answered as the panel suggests."""
    from glove.calibration_procedure import InputKind, Phase

    choose(page, "Procedure", "Actuator force (current → force)")
    choose(page, "Actuator or sensor", "middle")
    page.get_by_role("button", name="Start calibration").click()
    wait_until(lambda: app.calibration.session is not None, what="procedure started")
    deadline = time.monotonic() + 300
    while not (st := app.calibration.session.proc.state).finished:
        assert time.monotonic() < deadline, f"stuck at {st.title!r}"
        if st.expects.kind is InputKind.NONE:
            page.wait_for_timeout(300)
            continue
        name = "Accept this fit" if st.phase == Phase.REVIEW else \
            "Next" if st.expects.kind is InputKind.NUMBER else "Done, next"
        button = page.get_by_role("button", name=name, exact=True)
        if button.count() and button.first.is_visible():
            button.first.click()
            wait_until(lambda st=st: app.calibration.session.proc.state is not st, timeout_s=30,
                       what=f"step {st.title!r} answered")
        else:
            page.wait_for_timeout(200)
    assert st.phase == Phase.DONE, st.message


def test_calibration_status_is_true_right_after_the_first_save(app, chromium, artifacts_dir):
    page = open_app(chromium, app.port, width=1100, height=900)
    wait_until(lambda: len(app.views) == 1, what="the browser's view")
    app.submit(rq.CreatePatient(next(iter(app.views)), code="P-0201", hand_side="right"))
    page.get_by_text("Patient: P-0201").first.wait_for(timeout=15_000)
    page.get_by_text("Calibration: no glove connected").wait_for(timeout=10_000)
    page.get_by_role("tab", name="Glove").click()
    choose(page, "Glove port", "emulator")
    page.get_by_role("button", name="Connect glove", exact=True).click()
    wait_until(lambda: app.state.glove.connected, timeout_s=60,
               what=f"glove connected ({app.state.message})")

    # Before: the torque is saved, the force is still needed; both places say so.
    page.get_by_text("Calibration: thumb torque v1 saved; still needed before a grasp on the "
                     "glove: actuator force").wait_for(timeout=10_000)
    page.get_by_text("Not ready for grasps yet.").wait_for(timeout=10_000)
    assert page.get_by_role("cell", name="thumb torque").count() == 1
    assert page.get_by_role("cell", name="actuator force").count() == 0
    page.screenshot(path=str(artifacts_dir / "calibration_status_1_partly.png"))
    assert_page_plain(page)
    page.get_by_role("tab", name="Grasp").click()
    assert page.get_by_role("button", name="Run on glove").is_disabled()
    page.get_by_role("tab", name="Glove").click()

    # The first save in the app: the actuator force.
    _run_force_procedure(page, app)
    page.get_by_role("button", name="Save and apply").click()
    page.get_by_text("Saved and applied.", exact=True).wait_for(timeout=30_000)
    # At once, with no second procedure or reconnect:
    page.get_by_text("Calibration saved and applied: actuator force, version 1.").wait_for(
        timeout=5_000)
    assert app.state.calibration.valid
    page.get_by_text("Calibration: ready for grasps (actuator force v1, thumb torque v1,"
                     ).wait_for(timeout=5_000)
    page.get_by_text("This glove is calibrated and ready for grasps.").wait_for(timeout=5_000)
    assert page.get_by_text("Not ready for grasps yet.").count() == 0
    assert page.get_by_role("cell", name="actuator force").count() == 1
    assert page.get_by_role("cell", name="thumb torque").count() == 1
    page.screenshot(path=str(artifacts_dir / "calibration_status_2_after_first_save.png"),
                    full_page=True)
    assert_page_plain(page)
    page.get_by_role("tab", name="Grasp").click()
    assert page.get_by_role("button", name="Run on glove").is_enabled()

    # A browser opened now is built from the same status.
    second = open_app(chromium, app.port, width=1100, height=900)
    second.get_by_text("Calibration: ready for grasps (actuator force v1, thumb torque v1,"
                       ).wait_for(timeout=30_000)
    second.get_by_role("tab", name="Glove").click()
    second.get_by_text("This glove is calibrated and ready for grasps.").wait_for(
        timeout=10_000)
    second.screenshot(path=str(artifacts_dir / "calibration_status_3_second_browser.png"))
    assert_page_plain(second)
    second.close()
    page.close()
