"""The patient export in real Chromium: "Export this patient (CSV)" downloads a zip of CSV
tables to the browser, and what it holds reads back as the stored trial and its samples.
Screenshot in test-artifacts/."""

from __future__ import annotations

import io
import json
import zipfile

import pandas as pd
import pytest

from app import requests as rq
from app.config import AppConfig
from app.wiring import build_app
from sessions.review import patient_sessions, trial_samples
from tests.browser_util import OPERATORS, assert_page_plain, open_app, wait_until, with_operators

pytestmark = [pytest.mark.browser, pytest.mark.slow]


@pytest.fixture()
def app(tmp_path):
    a = with_operators(build_app(AppConfig(port=8350, db_path=str(tmp_path / "s.db"), policy_path="scripted",
                                           export_dir=str(tmp_path / "exports")))).start()
    yield a
    a.stop()


def test_export_downloads_the_patients_tables_to_the_browser(app, chromium, artifacts_dir,
                                                             tmp_path):
    page = open_app(chromium, app.port, width=1100, height=820)
    wait_until(lambda: len(app.views) == 1, what="the browser's view")
    app.submit(rq.CreatePatient(next(iter(app.views)), code="P-0301", hand_side="left"))
    page.get_by_text("Patient: P-0301").first.wait_for(timeout=15_000)
    page.get_by_role("tab", name="Grasp").click()
    page.get_by_role("button", name="Preview in simulation").click()
    wait_until(lambda: app.state.result is not None, timeout_s=60, what="the preview's result")
    app.recorder.flush()
    sessions = patient_sessions(app.store, "P-0301")
    trials = [t.trial for s in sessions for t in s.trials]
    assert len(trials) == 1
    n_samples = len(trial_samples(app.store, trials[0].id).t_s)
    assert n_samples > 10

    page.get_by_role("tab", name="Review").click()
    with page.expect_download(timeout=60_000) as info:
        page.get_by_role("button", name="Export this patient (CSV)").click()
    download = info.value
    assert download.suggested_filename.startswith("P-0301-")
    assert download.suggested_filename.endswith(".zip")
    saved = tmp_path / download.suggested_filename
    download.save_as(saved)
    page.get_by_text("is downloading to this computer").first.wait_for(timeout=10_000)
    page.screenshot(path=str(artifacts_dir / "export_downloaded.png"))
    assert_page_plain(page)

    with zipfile.ZipFile(saved) as z:
        names = {n.split("/", 1)[1]: n for n in z.namelist()}
        assert {"patients.csv", "trials.csv", "samples.csv", "columns.csv",
                "export.json"} <= set(names)
        patients = pd.read_csv(io.BytesIO(z.read(names["patients.csv"])))
        got_trials = pd.read_csv(io.BytesIO(z.read(names["trials.csv"])))
        samples = pd.read_csv(io.BytesIO(z.read(names["samples.csv"])))
        manifest = json.loads(z.read(names["export.json"]))
    assert manifest["exported_by"] == OPERATORS["engineer"][0]   # who signed in there
    assert list(patients["code"]) == ["P-0301"]
    assert list(got_trials["id"]) == [trials[0].id]
    assert got_trials["status"].iloc[0] == trials[0].status
    assert len(samples) == n_samples and set(samples["trial_id"]) == {trials[0].id}
    assert samples["t_s"].is_monotonic_increasing
    # No copy of the patient's data is left on the server.
    assert not (tmp_path / "exports").exists()
    assert app.wait_idle()
    details = [e.detail for e in app.store.events(session_id=app.state.session_id)]
    assert any(d.startswith("patient P-0301 exported to a browser as P-0301-")
               for d in details), details
    page.close()
