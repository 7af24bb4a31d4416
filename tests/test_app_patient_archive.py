"""Archiving a patient in the app: every record kept, no grasp runs until restored, and never
while a grasp runs; each change is kept with the operator's name."""

from __future__ import annotations

import pytest

from app import requests as rq
from tests.browser_util import assert_plain_words
from tests.drill_util import handle, make_app, wait_trial_ended


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    a = make_app(tmp_path_factory.mktemp("archive"), operator="dr-archive",
                 trial_duration_s=3.0)
    yield a
    a.stop()


@pytest.mark.slow
def test_an_archived_patient_runs_no_grasp_until_restored(app):
    assert handle(app, rq.ArchivePatient(client_id=-1)) == "Choose a patient first."
    assert handle(app, rq.CreatePatient(client_id=-1, code="P-0611")) == \
        "Patient P-0611 created."
    msg = handle(app, rq.ArchivePatient(client_id=-1, archived=True))
    assert msg.startswith("P-0611 archived: every record is kept"), msg
    assert app.store.get_patient("P-0611").archived
    assert app.state.session_id is None

    msg = handle(app, rq.Preview(client_id=-1, grasp="cylinder", object_name="glue_jar"))
    assert msg.startswith("P-0611 is archived: restore the patient"), msg
    assert_plain_words(msg)
    assert app.state.trial.phase == "idle" and not app.sim_runner.busy

    assert handle(app, rq.ArchivePatient(client_id=-1, archived=False)) == "P-0611 restored."
    msg = handle(app, rq.Preview(client_id=-1, grasp="cylinder", object_name="glue_jar"))
    assert app.state.trial.phase == "running", msg
    # Not while a grasp runs: the patient the trial belongs to stays as it is.
    msg = handle(app, rq.ArchivePatient(client_id=-1, archived=True))
    assert msg.startswith("Wait for the grasp"), msg
    wait_trial_ended(app, timeout_s=60.0)
    assert not app.store.get_patient("P-0611").archived
    changes = [(c.field, c.changed_by) for c in app.store.patient_changes("P-0611")]
    assert changes == [("archived_at", "dr-archive")] * 2
