"""Synthetic observations for tests, benchmarks and demos of the session store."""

from __future__ import annotations

import math
from collections.abc import Iterable

from glove.device import (
    N_ACTUATORS,
    ActuatorSetpoint,
    Command,
    Fault,
    Mode,
    Observation,
)
from glove.grasps import GRASP_TYPES, grasp_type
from sessions.db import write_txn
from sessions.schema import to_us
from sessions.store import SessionStore

STROKE_M = 0.02  # a plausible lead-screw stroke for the synthetic closing motion


def observation(t_s: float, *, grasp: str = "cylinder", period_s: float = 2.0,
                force_scale: float = 1.0, faults: Fault = Fault.NONE) -> Observation:
    """A smooth grasp-like observation at device time t_s: the digits close, forces ramp to a
    plateau; actuators the grasp holds in POSITION mode carry no planned force."""
    g = grasp_type(grasp)
    ramp = 0.5 - 0.5 * math.cos(math.pi * min(t_s % period_s / period_s, 1.0))
    planned = [8.0 * force_scale * ramp] * (N_ACTUATORS - 1) + [0.2 * force_scale * ramp]
    measured = [p * (0.9 + 0.05 * math.sin(7.0 * t_s + i)) for i, p in enumerate(planned)]
    position = [STROKE_M * ramp] * (N_ACTUATORS - 1) + [0.8 * ramp]
    speed = [STROKE_M * 0.5 * math.pi / period_s * math.sin(math.pi * ramp)] * N_ACTUATORS
    setpoints = tuple(
        ActuatorSetpoint(Mode.FORCE, planned[i]) if mode == Mode.FORCE
        else ActuatorSetpoint(Mode.POSITION, STROKE_M * g.hold_fraction[i])
        for i, mode in enumerate(g.control))
    return Observation(time_s=t_s, position=tuple(position), force=tuple(measured),
                       speed=tuple(speed), fingertip_force_n=(1.5 * ramp, 1.2 * ramp),
                       faults=faults, commanded=Command(setpoints))


def write_samples(store: SessionStore, trial_id: int, observations: Iterable[Observation]) -> int:
    """Insert samples of a trial that has none yet directly (no recorder thread), timed from
    the first as the recorder does: for tests and demo data."""
    from sessions.recorder import INSERT_SAMPLE_SQL, sample_row

    obs = list(observations)
    if not obs:
        return 0
    t0_us = to_us(obs[0].time_s)
    rows = [sample_row(trial_id, o, t0_us=t0_us) for o in obs]
    with store._lock, write_txn(store.db):
        store.db.execute("UPDATE trials SET device_t0_us = ? WHERE id = ?", (t0_us, trial_id))
        store.db.conn.executemany(INSERT_SAMPLE_SQL, rows)
    return len(rows)


def demo_history(store: SessionStore, patient_code: str = "P-0001", *, n_sessions: int = 3,
                 rate_hz: float = 10.0, trial_s: float = 2.0) -> list[int]:
    """A patient with sessions of trials over every grasp type, successes improving from
    session to session (trial k of session s succeeds when k < s + 1) and forces falling by
    10 % a session. Returns session ids."""
    store.create_patient(patient_code, "right", force_limits={"little": 8.0})
    store.update_patient(patient_code, force_limits={"little": 7.0}, changed_by="demo")
    store.register_glove("demo-glove", "1.0.0")
    store.add_calibration("demo-glove", "current_force", {"r_poly": [0.1, 0.2]},
                          operator="demo", mape_pct=21.15, max_error=1.3, n_fit=135,
                          n_validate=90)
    ids = []
    n = int(trial_s * rate_hz)
    for s in range(n_sessions):
        session = store.start_session(patient_code, "demo-glove", operator="demo",
                                      device_kind="sim")
        for grasp in GRASP_TYPES:
            for k in range(3):
                trial = store.start_trial(session.id, grasp, f"{grasp} object",
                                          policy_name="ddpg", policy_version="1.0", seed=k)
                write_samples(store, trial.id, (
                    observation(i / rate_hz, grasp=grasp, force_scale=1.0 - 0.1 * s)
                    for i in range(n)))
                store.end_trial(trial.id, status="completed", success=k < s + 1,
                                slip_m=0.001 * k)
        store.end_session(session.id)
        ids.append(session.id)
    return ids
