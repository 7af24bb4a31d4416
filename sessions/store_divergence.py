"""The session store's divergence figures (issue 19): per glove trial, how far the glove's
measured position and force departed from the simulation's replay of the same commands on
the patient's identified hand, per actuator, and their trend over sessions.

The store keeps numbers, not the replay: `sim.replay` computes them and the app hands them
here, so this layer needs no simulator.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from glove.device import ACTUATORS
from sessions import validate as v
from sessions.db import one_row, utc_now, write_txn
from sessions.records import DivergenceTrendPoint, TrialDivergence
from sessions.schema import force_rms_col, position_rms_col
from sessions.store_base import StoreBase, locked

_FIGURES = tuple(c for a in ACTUATORS for c in (position_rms_col(a), force_rms_col(a)))


def _figures(name: str, values: Sequence[float]) -> tuple[float, ...]:
    if len(values) != len(ACTUATORS):
        raise v.fail(name, f"must have {len(ACTUATORS)} entries (one per actuator: "
                           f"{', '.join(ACTUATORS)}), got {len(values)}")
    return tuple(v.number(f"{name}[{a}]", x, lo=0.0) for a, x in zip(ACTUATORS, values,
                                                                     strict=True))


class DivergenceQueries(StoreBase):
    """A glove trial's divergence from its replay, and a patient's divergence trend."""

    @locked
    def save_divergence(self, trial_id: int, *, hand_id: int | None, n_samples: int,
                        position_rms: Sequence[float], force_rms: Sequence[float]
                        ) -> TrialDivergence:
        """Store (or replace: a replay run again) a glove trial's divergence. Position RMS
        in m (rad for thumb_cmc), force RMS in N (N·m), per actuator in ACTUATORS order;
        hand_id: the identified hand the replay simulated (None: the default hand)."""
        trial = self._get_trial(trial_id)
        session = self._get_session(trial.session_id)
        if session.device_kind == "sim":
            raise v.fail("trial", f"{trial.id} ran in the simulation: only a trial on a glove "
                                  "has a replay to diverge from")
        if trial.status == "running":
            raise v.fail("trial", f"{trial.id} is still running")
        if hand_id is not None:
            hand = self._get_hand_row(v.record_id("hand id", hand_id))
            if hand["patient_id"] != session.patient_id:
                raise v.fail("hand id", f"{hand_id} is another patient's hand")
        row: dict[str, Any] = {"trial_id": trial.id, "hand_id": hand_id,
                               "n_samples": v.integer("n_samples", n_samples, lo=1),
                               "created_at": utc_now()}
        pos, force = _figures("position_rms", position_rms), _figures("force_rms", force_rms)
        for a, p_rms, f_rms in zip(ACTUATORS, pos, force, strict=True):
            row[position_rms_col(a)], row[force_rms_col(a)] = p_rms, f_rms
        with write_txn(self.db):
            self.db.table("trial_divergences").insert(row, replace=True)
        return self._get_divergence(trial.id)

    @locked
    def trial_divergence(self, trial_id: int) -> TrialDivergence | None:
        """The trial's stored divergence; None where none was computed."""
        trial = self._get_trial(trial_id)
        row = next(self.db.query("SELECT * FROM trial_divergences WHERE trial_id = ?",
                                 (trial.id,)), None)
        return None if row is None else TrialDivergence.from_row(row)

    @locked
    def divergence_trend(self, patient_code: str) -> list[DivergenceTrendPoint]:
        """Per session with glove trials that have a divergence, oldest first: the mean of
        each figure over those trials."""
        patient = self._get_patient(patient_code)
        means = ", ".join(f"AVG(d.{c}) AS {c}" for c in _FIGURES)
        rows = self.db.query(
            f"SELECT s.id AS session_id, s.started_at, COUNT(*) AS n_trials, {means}"
            " FROM trial_divergences d JOIN trials t ON t.id = d.trial_id"
            " JOIN sessions s ON s.id = t.session_id WHERE s.patient_id = ?"
            " GROUP BY s.id ORDER BY s.started_at, s.id", (patient.id,))
        return [DivergenceTrendPoint.from_row(r) for r in rows]

    def _get_divergence(self, trial_id: int) -> TrialDivergence:
        return TrialDivergence.from_row(one_row(
            self.db, "SELECT * FROM trial_divergences WHERE trial_id = ?", (trial_id,),
            f"divergence of trial {trial_id}"))
