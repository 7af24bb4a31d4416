"""The app loop's table: every request (app/requests.py) and message (app/messages.py) has a
handler, and the table names no other type. Then the patient-limits request, which had none:
it changes the stored limits (audited with the operator) and the runners' limits at once."""

from __future__ import annotations

import inspect
import typing

import pytest

from app import messages
from app import requests as rq
from policy.safety import SafetyLimits
from sessions.errors import SessionStoreError
from tests.browser_util import assert_plain_words
from tests.drill_util import handle, make_app


def _classes(module: object) -> set[type]:
    return {c for _, c in inspect.getmembers(module, inspect.isclass)
            if c.__module__ == module.__name__}   # type: ignore[attr-defined]


# The bases are never sent themselves: Request, and StartsMotion (a start that Stop cancels).
REQUESTS = {c for c in _classes(rq) if issubclass(c, rq.Request)
            and c not in (rq.Request, rq.StartsMotion)}
MESSAGES = _classes(messages)


@pytest.fixture(scope="module")
def app(tmp_path_factory):
    a = make_app(tmp_path_factory.mktemp("dispatch"), operator="dr-test")
    yield a
    a.stop()


def test_every_request_and_message_has_a_handler(app):
    assert REQUESTS and set(typing.get_args(messages.Message)) == MESSAGES
    table = set(app.dispatch)
    assert not (REQUESTS | MESSAGES) - table, f"no handler: {(REQUESTS | MESSAGES) - table}"
    assert not table - (REQUESTS | MESSAGES), f"not a request: {table - REQUESTS - MESSAGES}"
    assert all(callable(h) for h in app.dispatch.values())


def test_a_type_missing_from_the_table_is_refused_with_a_message(app, caplog):
    class Unknown(rq.Request):
        pass

    msg = handle(app, Unknown(client_id=-1))
    # The therapist reads plain words; the log keeps the engineer's.
    assert msg.startswith("That could not be done"), msg
    assert_plain_words(msg)
    assert any("no handler for" in r.getMessage() or "no handler for" in (r.exc_text or "")
               for r in caplog.records), caplog.text


def test_update_patient_limits_changes_store_and_runners(app):
    msg = handle(app, rq.UpdatePatientLimits(client_id=-1, force_limits=(9.0,) * 5 + (0.3,)))
    assert msg == "Choose or create a patient first.", msg

    assert handle(app, rq.CreatePatient(client_id=-1, code="P-0321")) == "Patient P-0321 created."
    before = app.store.get_patient("P-0321")
    new = (10.0, 11.0, 12.0, 9.0, 8.0, 0.25)
    msg = handle(app, rq.UpdatePatientLimits(client_id=-1, force_limits=new, notes="eased"))
    assert msg == "Changes to P-0321 saved.", msg
    after = app.store.get_patient("P-0321")
    assert after.force_limits == new and after.notes == "eased"
    assert after.range_limits_frac == before.range_limits_frac
    assert app.sim_runner.limits.force_max == new
    changes = app.store.patient_changes("P-0321")
    assert {c.changed_by for c in changes} == {"dr-test"} and len(changes) == 7

    # Notes only: the limits stay as they are.
    assert handle(app, rq.UpdatePatientLimits(client_id=-1, notes="n")).endswith("saved.")
    assert app.store.get_patient("P-0321").force_limits == new


def test_update_patient_limits_refused_beyond_the_device(app):
    handle(app, rq.SelectPatient(client_id=-1, code="P-0321"))
    assert app.state.patient == "P-0321"
    before = app.store.get_patient("P-0321")
    msg = handle(app, rq.UpdatePatientLimits(client_id=-1, force_limits=(13.5,) * 5 + (0.3,)))
    assert msg.startswith("Limits not changed: Thumb limit (N): 13.5 is above the glove's "
                          "maximum of 13 N"), msg
    assert app.store.get_patient("P-0321") == before
    assert app.sim_runner.limits.force_max == before.force_limits


def test_the_patients_stored_range_of_motion_reaches_both_runners(app):
    """The store keeps a range of motion per actuator; the runners enforce it (it was stored
    and never applied)."""
    app.store.create_patient("P-0902", "right", range_limits_frac={"ring": 0.6})
    handle(app, rq.SelectPatient(client_id=-1, code="P-0902"))
    lim = app.runners.sim.limits
    full = SafetyLimits.for_device(app.core.params)
    lo, hi = full.position_min[3], full.position_max[3]
    assert lim.position_max[3] == pytest.approx(lo + 0.6 * (hi - lo))
    assert lim.position_max[1] == full.position_max[1]


def test_a_patient_whose_record_cannot_be_read_gets_no_force(app, monkeypatch):
    handle(app, rq.CreatePatient(client_id=-1, code="P-0903"))
    def unreadable(code):
        raise SessionStoreError(f"patient {code}: the database is unreadable")
    monkeypatch.setattr(app.store, "get_patient", unreadable)
    assert app.runners.limits().force_max == (0.0,) * 6     # not the device's 13 N
