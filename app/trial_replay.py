"""A stored glove trial replayed in the simulation (issue 19): the same task (grasp, object,
the trial's seed) on the patient's identified hand, the trial's own commands period by
period; the divergence figures are stored with the trial (`sessions.store_divergence`).

Runs on the app's loop thread when nothing moves (a trial of 20 s replays in about a second
on two cores), so it never competes with a grasp on the glove for the processor.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from glove.device import GraspTask
from glove.params import GloveParams
from sessions.errors import SessionStoreError
from sessions.records import HandRecord, TrialDivergence
from sessions.review import trial_samples
from sessions.store import SessionStore
from sim.hand_profile import hand_options
from sim.model import PatientProfile
from sim.replay import Replay, divergence, replay_commands


@dataclass(frozen=True)
class TrialReplay:
    """A glove trial beside its replay: time from the trial's start (s), the glove's and
    the simulation's position (m; rad) and force (N; N·m), (n, 6), and the stored figures."""

    trial_id: int
    t_s: np.ndarray
    glove_position: np.ndarray
    glove_force: np.ndarray
    replay: Replay
    divergence: TrialDivergence
    hand: HandRecord | None


def replay_trial(store: SessionStore, trial_id: int, params: GloveParams,
                 hand: HandRecord | None) -> TrialReplay:
    """Replay a stored glove trial on `hand` (None: the default hand), store its divergence
    and return both. SessionStoreError (its text for the therapist) where it cannot be:
    a preview, a trial still running, one without samples or from before the samples kept
    their position setpoints."""
    trial = store.get_trial(trial_id)
    session = store.get_session(trial.session_id)
    if session.device_kind == "sim":
        raise SessionStoreError("a preview ran in the simulation already; only a trial on "
                                "the glove is compared with one")
    samples = trial_samples(store, trial.id)
    if len(samples) < 2:
        raise SessionStoreError(f"trial {trial.id} has too few samples to compare")
    try:
        commands = samples.commands()
    except ValueError as exc:
        # A trial recorded before schema version 10 kept no position setpoints.
        raise SessionStoreError(f"trial {trial.id} was recorded before the glove's position "
                                "commands were kept, so it cannot be replayed") from exc
    if any(c is None for c in commands):
        raise SessionStoreError(f"trial {trial.id} cannot be replayed: a sample holds no "
                                "command")
    options = {} if hand is None else hand_options(PatientProfile(**hand.profile))
    task = GraspTask(trial.grasp_type, trial.object_name, seed=trial.seed, options=options)
    replay = replay_commands(task, [c for c in commands if c is not None], params=params)
    d = divergence(samples.position, samples.measured, replay)
    stored = store.save_divergence(trial.id, hand_id=None if hand is None else hand.id,
                                   n_samples=d.n_samples, position_rms=d.position_rms,
                                   force_rms=d.force_rms)
    n = d.n_samples
    return TrialReplay(trial.id, samples.t_rel_s[:n], samples.position[:n],
                       samples.measured[:n], replay, stored, hand)
