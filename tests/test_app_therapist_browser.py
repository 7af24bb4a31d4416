"""A therapist's path end to end in real Chromium: patient, preview, glove run, Stop, review.

Screenshots land in test-artifacts/ for inspection.
"""

from __future__ import annotations

import subprocess
import sys

import pytest

from app.config import AppConfig
from app.wiring import build_app
from policy.runner import RunnerSample
from tests.browser_util import choose, field, open_app, wait_until

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture(scope="module")
def calibrated_db(tmp_path_factory, firmware_built):
    """A technician calibrated the emulated glove beforehand: the middle finger's current->
    force (shared by the five identical linear actuators, as in the paper) and the thumb's
    current->torque, with the real procedures on two emulators of the same glove."""
    db = tmp_path_factory.mktemp("clinic") / "sessions.db"
    base = [sys.executable, "-m", "app.cli", "calibrate", "--glove", "emulator", "--db",
            str(db), "--operator", "tech", "--json"]
    procs = [subprocess.Popen([*base, "--procedure", "current-force", "--digit", "middle"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True),
             subprocess.Popen([*base, "--procedure", "current-torque"],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)]
    for p in procs:
        out, err = p.communicate(timeout=600)
        assert p.returncode == 0, err
    return db


@pytest.fixture()
def app(calibrated_db, tmp_path, firmware_built):
    # A long grasp, so that Stop lands mid-grasp even when the software-rendered page is slow.
    a = build_app(AppConfig(port=8190, db_path=str(calibrated_db), glove_trial_duration_s=15.0,
                            export_dir=str(tmp_path / "exports"))).start()
    yield a
    a.stop()


def _click(page, name: str) -> None:
    page.get_by_role("button", name=name).first.click()


def _tab(page, name: str) -> None:
    page.get_by_role("tab", name=name).click()


def test_preview_run_stop_review(app, chromium, artifacts_dir):
    page = open_app(chromium, app.port)
    # 1. Create a patient (the Patient tab is open at start).
    page.get_by_text("New patient").click()
    field(page, "Patient code").fill("P-0042")
    _click(page, "Create patient")
    page.get_by_text("Patient: P-0042").first.wait_for(timeout=15_000)
    assert app.state.patient == "P-0042"

    # 2. Preview a cylinder grasp of the glue jar in simulation.
    _tab(page, "Grasp")
    assert page.get_by_role("combobox", name="Grasp type").input_value() == "cylinder"
    assert page.get_by_role("combobox", name="Object").input_value() == "Glue jar (200 g)"
    _click(page, "Preview in simulation")
    wait_until(lambda: app.state.trial.phase == "running", what="preview running")
    page.screenshot(path=str(artifacts_dir / "therapist_1_preview_running.png"))
    wait_until(lambda: app.state.result is not None, timeout_s=30, what="preview result")
    assert app.state.result_source == "sim" and app.state.result.status == "completed"
    page.get_by_text("SIMULATION preview) — completed").wait_for(timeout=10_000)
    page.screenshot(path=str(artifacts_dir / "therapist_2_preview_result.png"))

    # 3. Connect the emulated glove and run the same grasp on it.
    _tab(page, "Glove")
    choose(page, "Glove port", "emulator")
    _click(page, "Connect glove")
    wait_until(lambda: app.state.glove.connected, timeout_s=60,
               what=f"glove connected ({app.state.message})")
    page.get_by_text("— connected").first.wait_for(timeout=10_000)
    assert app.glove_runner is not None and app.state.calibration.valid
    page.screenshot(path=str(artifacts_dir / "therapist_3_glove_connected.png"))
    _tab(page, "Grasp")
    _click(page, "Run on glove")
    _click(page, "Yes, start the glove")
    wait_until(lambda: app.state.trial.phase == "running" and app.state.trial.source == "glove",
               timeout_s=15, what="glove trial running")
    samples: list[RunnerSample] = []
    app.glove_runner.add_listener(lambda i: samples.append(i) if isinstance(i, RunnerSample)
                                  else None)
    wait_until(lambda: len(samples) >= 8, timeout_s=15, what="glove moving")

    closing = app.hub.glove.observation().position[1]
    assert closing > 0.0005                      # the index finger has moved (m)

    # 4. Stop mid-grasp: motion stops, the glove opens.
    _click(page, "Stop")
    wait_until(lambda: app.state.trial.phase == "idle", timeout_s=15, what="trial ended")
    assert app.state.result.status == "stopped" and app.state.result_source == "glove", (
        app.state.result, [(e.kind, e.detail) for e in app.store.events(
            session_id=app.state.session_id)])
    n_at_stop = len(samples)
    page.get_by_text("EMULATED glove: simulated hand and object) — stopped").wait_for(
        timeout=10_000)
    page.screenshot(path=str(artifacts_dir / "therapist_4_glove_stopped.png"))
    wait_until(lambda: app.hub.glove.observation().position[1] < closing - 0.0002,
               timeout_s=10, what="the glove opening after Stop")
    assert len(samples) == n_at_stop            # no policy command after the stop

    # 5. The review shows both trials.
    _tab(page, "Review")
    page.get_by_text("session(s)").first.wait_for(timeout=10_000)
    page.get_by_role("combobox", name="Trial").click()
    options = page.get_by_role("option").all_inner_texts()
    assert any("sim" in o and "glue_jar" in o and "completed" in o for o in options), options
    assert any("emulator" in o and "stopped" in o for o in options), options
    page.get_by_role("option").filter(has_text="emulator").first.click()
    _click(page, "Show trial")
    page.screenshot(path=str(artifacts_dir / "therapist_5_review.png"))
