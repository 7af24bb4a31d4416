"""The patient's hand identification in the app, in real Chromium (issue 19): on the emulated
glove (its hand the simulation's default, the hidden truth), the therapist runs the guided
procedure from the Glove tab, sees the fit plot (stroke in mm against force in N, per digit),
saves it on the patient's record, and the Patient view shows it as the hand previews use.
Screenshots land in test-artifacts/. The sweeps run at real time: about a minute and a half."""

from __future__ import annotations

import pytest

from app.config import AppConfig
from app.wiring import build_app
from glove.calibration_procedure import Phase
from sessions import SessionStore
from tests.browser_util import (
    OPERATORS,
    assert_page_plain,
    choose,
    open_app,
    wait_until,
    with_operators,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]

PATIENT = "P-0077"
TRUTH_MCP = 0.03   # the emulator's hand: sim.model.PatientProfile's default


@pytest.fixture()
def app(tmp_path, firmware_built):
    db = tmp_path / "s.db"
    with SessionStore(db) as store:
        store.create_patient(PATIENT, "right")
    a = with_operators(build_app(AppConfig(port=8198, db_path=str(db), policy_path="scripted",
                                           export_dir=str(tmp_path / "exports")))).start()
    yield a
    a.stop()


def _click(page, name: str) -> None:
    page.get_by_role("button", name=name).first.click()


def _phase(app) -> Phase | None:
    s = app.calibration.session
    return None if s is None else s.proc.state.phase


def test_identify_the_patients_hand_in_the_app(app, chromium, artifacts_dir):
    page = open_app(chromium, app.port, height=1100)
    choose(page, "Patient", PATIENT)
    _click(page, "Use this patient")
    page.get_by_text("Hand: not identified yet").first.wait_for(timeout=15_000)

    page.get_by_role("tab", name="Glove").click()
    choose(page, "Glove port", "emulator")
    _click(page, "Connect glove")
    wait_until(lambda: app.state.glove.connected, timeout_s=90, what="emulator connected")
    choose(page, "Procedure", "Patient's hand stiffness (relaxed hand)")
    _click(page, "Start calibration")
    # How the fingers rest, first: the emulated hand's rest straight, as suggested (0°).
    page.get_by_text("How the fingers rest: knuckles").first.wait_for(timeout=20_000)
    (view,) = app.views.values()
    wait_until(lambda: view.cal_value.visible and view.cal_value.value == 0.0, timeout_s=10,
               what="the rest's number, suggested 0")
    page.screenshot(path=str(artifacts_dir / "hand_identification_0_rest.png"))
    assert_page_plain(page)
    _click(page, "Next")
    page.get_by_text("How the fingers rest: middle and end joints").first.wait_for(
        timeout=20_000)
    _click(page, "Next")
    page.get_by_text("Relaxed hand in the glove").first.wait_for(timeout=20_000)
    assert_page_plain(page)
    _click(page, "Done, next")
    wait_until(lambda: _phase(app) in (Phase.REVIEW, Phase.FAILED, Phase.CANCELLED),
               timeout_s=300, what="the sweeps and the fit")
    assert _phase(app) is Phase.REVIEW, app.calibration.session.proc.state
    page.get_by_text("The hand is supple.").first.wait_for(timeout=20_000)
    page.get_by_text("Index finger: force while closing, measured and fitted").first \
        .wait_for(timeout=20_000)
    page.locator(".u-legend").last.scroll_into_view_if_needed()
    page.screenshot(path=str(artifacts_dir / "hand_identification_1_fit.png"))
    # The axis labels, with units: uPlot draws them on its canvas (no text in the page to
    # find), so the plot's configuration as sent to this browser is checked (and the
    # screenshot shows them).
    axes = view.hand_plot._impl.props.axes
    assert [a["label"] for a in axes] == ["stroke (mm)", "force (N)"], axes
    assert_page_plain(page)

    _click(page, "Accept this fit")
    wait_until(lambda: _phase(app) is Phase.DONE, timeout_s=20, what="accepted")
    _click(page, "Save on the patient's record")
    wait_until(lambda: app.store.active_hand(PATIENT) is not None, timeout_s=20,
               what="the hand stored")
    rec = app.store.active_hand(PATIENT)
    assert rec is not None and rec.status == "identified" and rec.glove_identity
    assert rec.operator == OPERATORS["engineer"][0]    # who signed in at the browser
    mcp = rec.profile["mcp_stiffness_nm_per_rad"]
    print(f"identified in the app: {rec.profile}, intervals {rec.intervals}")
    assert mcp == pytest.approx(TRUTH_MCP, rel=0.15)   # issue 19: within 15 % of the truth
    page.get_by_text(f"{PATIENT}'s hand saved (supple: MCP").first.wait_for(timeout=20_000)

    page.get_by_role("tab", name="Patient").click()
    page.get_by_text("Hand: supple, identified").first.wait_for(timeout=20_000)
    page.screenshot(path=str(artifacts_dir / "hand_identification_2_patient.png"))
    assert_page_plain(page)
