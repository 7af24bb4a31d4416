"""Review queries: a patient's history, a trial's samples as arrays, trends over sessions."""

from __future__ import annotations

import numpy as np
import pytest

from glove.grasps import GRASP_TYPES
from sessions import NotFoundError, SessionStore, patient_sessions, patient_trends, trial_samples
from sessions.review import FORCE_UNITS
from sessions.synthetic import demo_history


@pytest.fixture(scope="module")
def store(tmp_path_factory):
    s = SessionStore(tmp_path_factory.mktemp("review") / "s.db")
    demo_history(s, "P-0001", n_sessions=3)
    s.create_patient("P-0002", "left")  # a patient with no sessions yet
    yield s
    s.close()


def test_patient_sessions_with_trial_results(store) -> None:
    history = patient_sessions(store, "P-0001")
    assert len(history) == 3
    assert [h.session.started_at for h in history] == sorted(h.session.started_at
                                                             for h in history)
    first = history[0]
    assert first.glove_identity == "demo-glove" and first.session.end_reason == "completed"
    assert len(first.trials) == 3 * len(GRASP_TYPES)
    assert {t.trial.grasp_type for t in first.trials} == set(GRASP_TYPES)
    assert all(t.n_samples == 20 and t.trial.status == "completed" for t in first.trials)
    assert [h.n_success for h in history] == [5, 10, 15]
    assert patient_sessions(store, "P-0002") == []
    with pytest.raises(NotFoundError):
        patient_sessions(store, "P-0404")


def test_trial_samples_are_plot_ready(store) -> None:
    tip = next(t.trial for t in patient_sessions(store, "P-0001")[0].trials
               if t.trial.grasp_type == "tip")
    s = trial_samples(store, tip.id)
    assert s.measured.shape == s.planned.shape == s.position.shape == (20, 6)
    assert s.fingertip_force_n.shape == (20, 2) and s.faults.dtype == np.int64
    assert s.t_rel_s[0] == 0.0 and np.all(np.diff(s.t_s) > 0)
    assert FORCE_UNITS == ("N",) * 5 + ("N·m",)
    # Planned vs measured for the force-controlled digits (thumb, index, thumb CMC).
    force_ctl = [0, 1, 5]
    assert not np.isnan(s.planned[:, force_ctl]).any()
    assert np.isnan(s.planned[:, 2:5]).all()
    np.testing.assert_allclose(s.measured[:, force_ctl], s.planned[:, force_ctl], rtol=0.2,
                               atol=1e-9)
    assert tip.peak_force_n == pytest.approx(s.measured[:, :5].max())
    later = trial_samples(store, tip.id, after_t_s=float(s.t_s[9]))
    assert len(later) == 10
    with pytest.raises(NotFoundError):
        trial_samples(store, 10_000)


def test_trends_per_grasp_over_sessions(store) -> None:
    trends = patient_trends(store, "P-0001")
    assert len(trends) == 3 * len(GRASP_TYPES)
    cyl = [p for p in trends if p.grasp_type == "cylinder"]
    assert [p.success_rate for p in cyl] == pytest.approx([1 / 3, 2 / 3, 1.0])
    assert all(p.n_trials == 3 for p in cyl)
    peaks = [p.mean_peak_force_n for p in cyl]
    assert peaks == sorted(peaks, reverse=True)  # demo forces fall 10 % a session
    assert patient_trends(store, "P-0002") == []
