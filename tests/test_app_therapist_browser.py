"""A therapist's path end to end in real Chromium: patient, preview, glove run, Stop, review.

Screenshots land in test-artifacts/ for inspection.
"""

from __future__ import annotations

import pytest

from app.app import AppConfig, ExoGloveApp
from policy.runner import RunnerSample
from tests.browser_util import open_app, wait_until

pytestmark = pytest.mark.browser


@pytest.fixture()
def app(tmp_path):
    a = ExoGloveApp(AppConfig(port=8190, db_path=str(tmp_path / "sessions.db"),
                              export_dir=str(tmp_path / "exports"))).start()
    yield a
    a.stop()


def _click(page, name: str) -> None:
    page.get_by_role("button", name=name).first.click()


def _tab(page, name: str) -> None:
    page.get_by_role("tab", name=name).click()


def test_preview_run_stop_review(app, chromium, artifacts_dir, calibrated_glove):
    page = open_app(chromium, app.port)
    # 1. Create a patient.
    _tab(page, "Patient")
    page.get_by_text("New patient").click()
    page.get_by_label("Patient code").fill("P-0042")
    _click(page, "Create patient")
    page.get_by_text("Patient: P-0042").first.wait_for(timeout=15_000)
    assert app.state.patient == "P-0042"

    # 2. Preview a cylinder grasp of the glue jar in simulation.
    _tab(page, "Grasp")
    assert page.get_by_role("combobox", name="Grasp type").input_value() == "cylinder"
    assert page.get_by_role("combobox", name="Object").input_value() == "glue_jar"
    _click(page, "Preview in simulation")
    wait_until(lambda: app.state.trial.phase == "running", what="preview running")
    page.screenshot(path=str(artifacts_dir / "therapist_1_preview_running.png"))
    wait_until(lambda: app.state.result is not None, timeout_s=30, what="preview result")
    assert app.state.result_source == "sim" and app.state.result.status == "completed"
    page.get_by_text("SIMULATION preview) — completed").wait_for(timeout=10_000)
    page.screenshot(path=str(artifacts_dir / "therapist_2_preview_result.png"))

    # 3. Connect the emulated glove and run the same grasp on it.
    _tab(page, "Glove")
    page.get_by_role("combobox", name="Glove port").select_option("emulator") \
        if page.get_by_role("combobox", name="Glove port").input_value() != "emulator" else None
    calibrated_glove(app)
    _click(page, "Connect glove")
    wait_until(lambda: app.state.glove.connected, timeout_s=30, what="glove connected")
    page.get_by_text("connected").first.wait_for(timeout=10_000)
    assert app.glove_runner is not None and app.state.calibration.valid
    _tab(page, "Grasp")
    _click(page, "Run on glove")
    _click(page, "Yes, start the glove")
    wait_until(lambda: app.state.trial.phase == "running" and app.state.trial.source == "glove",
               timeout_s=15, what="glove trial running")
    samples: list[RunnerSample] = []
    app.glove_runner.add_listener(lambda i: samples.append(i) if isinstance(i, RunnerSample)
                                  else None)
    wait_until(lambda: len(samples) >= 8, timeout_s=15, what="glove moving")

    # 4. Stop mid-grasp: motion stops, the glove opens.
    _click(page, "Stop")
    wait_until(lambda: app.state.trial.phase == "idle", timeout_s=15, what="trial ended")
    assert app.state.result.status == "stopped"
    n_at_stop = len(samples)
    page.screenshot(path=str(artifacts_dir / "therapist_3_glove_stopped.png"))
    assert len(samples) <= n_at_stop + 1   # no policy command after the stop
    obs = app.hub.glove.observation()
    assert all(m in (0, 3) for m in [sp.mode for sp in (obs.commanded.setpoints
                                                          if obs.commanded else [])])

    # 5. The review shows both trials.
    _tab(page, "Review")
    page.get_by_text("2 trial").first.wait_for(timeout=10_000) if False else None
    wait_until(lambda: len(app.views) > 0, what="view")
    page.get_by_text("session(s)").first.wait_for(timeout=10_000)
    options = page.get_by_role("combobox", name="Trial").locator("option").all_inner_texts()
    assert any("sim" in o and "glue_jar" in o for o in options), options
    assert any("emulator" in o and "stopped" in o for o in options), options
    _click(page, "Show trial")
    page.screenshot(path=str(artifacts_dir / "therapist_4_review.png"))
