"""A glove trial's divergence from its replay in the session store (schema v10): samples keep
their POSITION setpoints, so the trial's commands come back exactly; the figures are
validated by field, stored once per trial, trended per session and exported."""

from __future__ import annotations

import csv
import math

import pytest

from glove.device import ACTUATORS, Mode
from sessions import Recorder, SessionStore, SessionStoreError, trial_samples
from sessions.export import export
from sessions.synthetic import observation
from tests.test_hand_store import identified

N = len(ACTUATORS)


@pytest.fixture
def store(tmp_path):
    s = SessionStore(tmp_path / "s.db")
    s.create_patient("P-0001", "right")
    s.create_patient("P-0002", "left")
    s.register_glove("G-1", "1.0.0")
    yield s
    s.close()


def _trial(store, kind: str = "emulator", patient: str = "P-0001", end: bool = True) -> int:
    session = store.start_session(patient, "G-1", operator="ther", device_kind=kind)
    trial = store.start_trial(session.id, "lateral", "flat_box", policy_name="p",
                              policy_version="1", seed=7)
    if end:
        store.end_trial(trial.id, status="completed", peak_force_n=9.0)
    return trial.id


def _recorded(store, rec: Recorder) -> int:
    session = store.start_session("P-0001", "G-1", operator="ther", device_kind="emulator")
    return rec.start_trial(session.id, "lateral", "flat_box", policy_name="p",
                           policy_version="1", seed=7).id


def test_a_trials_commands_come_back_exactly_position_setpoints_included(store) -> None:
    sent = [observation(0.1 * k, grasp="lateral") for k in range(1, 21)]
    with Recorder(store) as rec:
        tid = _recorded(store, rec)
        for obs in sent:
            rec.record(tid, obs)
    back = trial_samples(store, tid).commands()
    assert back == [o.commanded for o in sent]
    assert any(sp.mode is Mode.POSITION for c in back for sp in c.setpoints)


def test_a_missing_position_setpoint_is_refused_not_guessed(store) -> None:
    with Recorder(store) as rec:
        tid = _recorded(store, rec)
        rec.record(tid, observation(0.1, grasp="lateral"))
    store.db.execute("UPDATE samples SET middle_planned_position_m = NULL")
    with pytest.raises(ValueError, match="no stored POSITION setpoint for middle"):
        trial_samples(store, tid).commands()


def test_divergence_is_stored_replaced_and_trended(store) -> None:
    hand = store.add_hand_identification("P-0001", "G-1", identified(0.5), operator="ther")
    first, second = _trial(store), _trial(store)
    assert store.trial_divergence(first) is None
    store.save_divergence(first, hand_id=hand.id, n_samples=40,
                          position_rms=[0.001] * N, force_rms=[0.5] * N)
    store.save_divergence(first, hand_id=hand.id, n_samples=40,      # replayed again
                          position_rms=[0.002] * N, force_rms=[1.0] * N)
    got = store.save_divergence(second, hand_id=None, n_samples=30,
                                position_rms=[0.004] * N, force_rms=[3.0] * N)
    assert got.hand_id is None and got.force_rms == (3.0,) * N
    d = store.trial_divergence(first)
    assert d is not None and (d.hand_id, d.n_samples, d.position_rms) == (hand.id, 40,
                                                                        (0.002,) * N)
    trend = store.divergence_trend("P-0001")
    assert [p.n_trials for p in trend] == [1, 1]
    assert [p.force_rms[0] for p in trend] == [1.0, 3.0]
    assert store.divergence_trend("P-0002") == []


@pytest.mark.parametrize(("kwargs", "field"), [
    ({"position_rms": [0.001] * (N - 1)}, "position_rms: must have 6 entries"),
    ({"force_rms": [0.5] * (N - 1) + [math.nan]}, r"force_rms\[thumb_cmc\]"),
    ({"force_rms": [-0.5] + [0.5] * (N - 1)}, r"force_rms\[thumb\]"),
    ({"n_samples": 0}, "n_samples"),
    ({"hand_id": 999}, "hand identification 999 not found"),
])
def test_bad_figures_are_refused_naming_the_field(store, kwargs, field) -> None:
    tid = _trial(store)
    args = {"hand_id": None, "n_samples": 10, "position_rms": [0.001] * N,
            "force_rms": [0.5] * N, **kwargs}
    with pytest.raises(SessionStoreError, match=field):
        store.save_divergence(tid, **args)
    assert store.trial_divergence(tid) is None


def test_only_an_ended_glove_trial_of_the_hands_patient_has_a_divergence(store) -> None:
    figures = {"n_samples": 10, "position_rms": [0.001] * N, "force_rms": [0.5] * N}
    with pytest.raises(SessionStoreError, match="ran in the simulation"):
        store.save_divergence(_trial(store, kind="sim"), hand_id=None, **figures)
    with pytest.raises(SessionStoreError, match="still running"):
        store.save_divergence(_trial(store, end=False), hand_id=None, **figures)
    other = store.add_hand_identification("P-0002", "G-1", identified(0.5), operator="ther")
    with pytest.raises(SessionStoreError, match="another patient's hand"):
        store.save_divergence(_trial(store), hand_id=other.id, **figures)


def test_divergence_goes_with_the_patients_export_with_units(store, tmp_path) -> None:
    tid = _trial(store)
    store.save_divergence(tid, hand_id=None, n_samples=12, position_rms=[0.003] * N,
                          force_rms=[2.0] * N)
    files = export(store, tmp_path / "out", patient_code="P-0001", exported_by="t1")
    with open(files["trial_divergences"], newline="") as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 1 and float(rows[0]["index_force_rms_n"]) == 2.0
    assert float(rows[0]["thumb_cmc_position_rms_rad"]) == 0.003


def test_a_trial_recorded_before_position_setpoints_were_kept_is_not_replayed(store) -> None:
    from app.trial_replay import replay_trial
    from glove.params import default_params

    with Recorder(store) as rec:
        tid = _recorded(store, rec)
        for k in range(1, 4):
            rec.record(tid, observation(0.1 * k, grasp="lateral"))
        rec.end_trial(tid, status="completed").result(timeout=10)
    store.db.execute("UPDATE samples SET middle_planned_position_m = NULL")
    with pytest.raises(SessionStoreError, match="recorded before the glove's position "
                                                "commands were kept"):
        replay_trial(store, tid, default_params(), None)
    assert store.trial_divergence(tid) is None
