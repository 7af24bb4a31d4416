"""The calibration panel in real Chromium: an FSR calibration on the emulated glove, from
start to a stored version the firmware holds."""

from __future__ import annotations

import pytest

from app.app import AppConfig, ExoGloveApp
from glove import protocol as p
from tests.browser_util import choose, open_app, wait_until

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture()
def app(tmp_path, firmware_built):
    a = ExoGloveApp(AppConfig(port=8210, db_path=str(tmp_path / "s.db"),
                              policy_path="scripted")).start()
    yield a
    a.stop()


def test_fsr_calibration_from_the_panel(app, chromium, artifacts_dir):
    page = open_app(chromium, app.port)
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
    wait_until(lambda: app._calibration is not None, what="procedure started")
    from glove.calibration_procedure import Phase

    for _ in range(60):   # every placement is a confirmation on the simulated bench
        st = app._calibration.proc.state
        if st.phase in (Phase.DONE, Phase.FAILED, Phase.CANCELLED):
            break
        button = page.get_by_role("button", name="Accept this fit") \
            if st.phase == Phase.REVIEW else page.get_by_role("button", name="Done, next")
        if button.count() and button.first.is_visible():
            n = st.step_index
            button.first.click()
            wait_until(lambda n=n: app._calibration.proc.state.step_index != n
                       or app._calibration.proc.state.finished, timeout_s=30, what="step")
        else:
            page.wait_for_timeout(200)
    assert app._calibration.proc.state.phase == Phase.DONE
    page.get_by_text("held-out MAPE").first.wait_for(timeout=10_000)
    page.screenshot(path=str(artifacts_dir / "calibration_fsr_review.png"))
    page.get_by_role("button", name="Save and apply").click()
    # "Saved and applied" appears once the app has stored the version and the firmware
    # read its table back.
    page.get_by_text("Saved and applied.", exact=True).wait_for(timeout=30_000)
    rec = app.store.active_calibrations(app.state.glove.identity)["fsr"]
    entry = rec.coefficients["sensors"]["index"]
    # The firmware now holds exactly the stored table (float32).
    back = app.hub.glove.calibration_data(p.CalKind.TABLE_READ, int(entry["table_target"]))
    n = len(entry["table_x"])
    assert back[:n] == pytest.approx(entry["table_x"], rel=1e-5)
    assert back[n:] == pytest.approx(entry["table_y"], rel=1e-5)
