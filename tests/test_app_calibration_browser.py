"""The calibration panel in real Chromium: an FSR and a current-force calibration on the
emulated glove, from start to a stored version the firmware holds."""

from __future__ import annotations

import time

import pytest

from app.config import AppConfig
from app.wiring import build_app
from glove import protocol as p
from glove.device import DeviceError
from tests.browser_util import (
    OPERATORS,
    assert_page_plain,
    choose,
    open_app,
    wait_until,
    with_operators,
)

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture()
def app(tmp_path, firmware_built):
    a = with_operators(build_app(AppConfig(port=8210, db_path=str(tmp_path / "s.db"),
                                           policy_path="scripted"))).start()
    yield a
    a.stop()


@pytest.fixture()
def page(app, chromium):
    """The app in a tab that closes after the test: a tab left open would reconnect to the
    next test's app (same port) and take control of it first."""
    pg = open_app(chromium, app.port)
    yield pg
    pg.close()


def test_fsr_calibration_from_the_panel(app, page, artifacts_dir):
    page.get_by_role("tab", name="Glove").click()
    choose(page, "Glove port", "emulator")
    page.get_by_role("button", name="Connect glove", exact=True).click()
    wait_until(lambda: app.state.glove.connected, timeout_s=60,
               what=f"glove connected ({app.state.message})")
    page.get_by_text("no calibration yet").wait_for(timeout=10_000)
    assert not app.state.calibration.valid
    choose(page, "Procedure", "Fingertip sensor (FSR)")
    choose(page, "Actuator or sensor", "index")
    page.get_by_role("button", name="Start calibration").click()
    wait_until(lambda: app.calibration.session is not None, what="procedure started")
    from glove.calibration_procedure import Phase

    for _ in range(60):   # every placement is a confirmation on the simulated bench
        st = app.calibration.session.proc.state
        if st.phase in (Phase.DONE, Phase.FAILED, Phase.CANCELLED):
            break
        button = page.get_by_role("button", name="Accept this fit") \
            if st.phase == Phase.REVIEW else page.get_by_role("button", name="Done, next")
        if button.count() and button.first.is_visible():
            n = st.step_index
            # The panel counts steps as the procedure (and `exoglove calibrate`) does.
            page.get_by_text(f"step {n} of {st.n_steps},").first.wait_for(timeout=10_000)
            button.first.click()
            wait_until(lambda n=n: app.calibration.session.proc.state.step_index != n
                       or app.calibration.session.proc.state.finished, timeout_s=30, what="step")
        else:
            page.wait_for_timeout(200)
    assert app.calibration.session.proc.state.phase == Phase.DONE
    # The review in plain words; the engineer's line waits in the closed "Technical detail".
    page.get_by_text("Fingertip sensor calibration of the index finger").first.wait_for(
        timeout=10_000)
    # The weights reach 1.96 N, the sensor's table 4 N: the technician reads where the
    # measurements end before saving.
    page.get_by_text("It was measured up to 1.96\u00a0N: the glove reads more, up to "
                     "4.00\u00a0N, from the fitted curve").first.wait_for(timeout=10_000)
    page.screenshot(path=str(artifacts_dir / "calibration_fsr_review.png"))
    assert_page_plain(page)
    # The glove refuses the table once (a busy firmware, a bad read-back): nothing is stored,
    # and the record keeps the calibration the glove uses.
    glove = app.hub.glove
    upload = glove.upload_table

    def refuse(*_args, **_kw):
        raise DeviceError("BAD_STATE")

    glove.upload_table = refuse
    page.get_by_role("button", name="Save and apply").click()
    page.get_by_text("Not saved: the glove did not take the new table").first.wait_for(
        timeout=30_000)
    page.screenshot(path=str(artifacts_dir / "calibration_not_saved.png"))
    assert "fsr" not in app.store.active_calibrations(app.state.glove.identity)
    glove.upload_table = upload
    page.get_by_role("button", name="Save and apply").click()
    # "Saved and applied" appears once the app has stored the version and the firmware
    # read its table back.
    page.get_by_text("Saved and applied.", exact=True).wait_for(timeout=30_000)
    rec = app.store.active_calibrations(app.state.glove.identity)["fsr"]
    assert rec.operator == OPERATORS["engineer"][0]    # who signed in at the browser
    entry = rec.coefficients["sensors"]["index"]
    # The firmware now holds exactly the stored table (float32).
    back = app.hub.glove.calibration_data(p.CalKind.TABLE_READ, int(entry["table_target"]))
    n = len(entry["table_x"])
    assert back[:n] == pytest.approx(entry["table_x"], rel=1e-5)
    assert back[n:] == pytest.approx(entry["table_y"], rel=1e-5)


def test_current_force_calibration_from_the_panel(app, page, artifacts_dir):
    """The sweep steps expect no input: the panel shows their progress with no Next button and
    the app presses through them on its own; only the set-up, the angles and the fit wait."""
    from glove.calibration_procedure import InputKind, Phase

    page.get_by_role("tab", name="Glove").click()
    choose(page, "Glove port", "emulator")
    page.get_by_role("button", name="Connect glove", exact=True).click()
    wait_until(lambda: app.state.glove.connected, timeout_s=60,
               what=f"glove connected ({app.state.message})")
    choose(page, "Procedure", "Actuator force (current → force)")
    choose(page, "Actuator or sensor", "index")
    page.get_by_role("button", name="Start calibration").click()
    wait_until(lambda: app.calibration.session is not None, what="procedure started")
    saw_progress = False
    deadline = time.monotonic() + 150
    while not (st := app.calibration.session.proc.state).finished:
        assert time.monotonic() < deadline, f"stuck at {st.title!r}"
        if st.expects.kind is InputKind.NONE:
            if not saw_progress and page.get_by_text("Working…").count():
                assert not page.get_by_role("button", name="Next").first.is_visible()
                page.screenshot(path=str(artifacts_dir / "calibration_force_sweep.png"))
                assert_page_plain(page)
                saw_progress = True
            page.wait_for_timeout(300)
            continue
        name = "Accept this fit" if st.phase == Phase.REVIEW else \
            "Next" if st.expects.kind is InputKind.NUMBER else "Done, next"
        button = page.get_by_role("button", name=name, exact=True)
        if button.count() and button.first.is_visible():
            button.first.click()   # an angle goes in as the suggested value the panel shows
            wait_until(lambda st=st: app.calibration.session.proc.state is not st, timeout_s=30,
                       what=f"step {st.title!r} answered")
        else:
            page.wait_for_timeout(200)
    assert st.phase == Phase.DONE, st.message
    assert saw_progress, "the panel never showed a sweep step in progress"
    page.get_by_text("Force calibration of the index finger").first.wait_for(timeout=10_000)
    page.get_by_role("button", name="Save and apply").click()
    page.get_by_text("Saved and applied.", exact=True).wait_for(timeout=30_000)
    rec = app.store.active_calibrations(app.state.glove.identity)["current_force"]
    entry = rec.coefficients["actuators"]["index"]
    # 135 fit pairs collected; the fit leaves out any it flags as outliers (noise-dependent).
    assert entry["n_fit"] + len(entry["outliers"]) == 135 and entry["n_validate"] == 90
    back = app.hub.glove.calibration_data(p.CalKind.TABLE_READ, int(entry["table_target"]))
    n = len(entry["table_x"])
    assert back[:n] == pytest.approx(entry["table_x"], rel=1e-5)
    assert back[n:] == pytest.approx(entry["table_y"], rel=1e-5)
