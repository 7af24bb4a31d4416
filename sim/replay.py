"""A glove trial's commands sent again to the simulated glove, and how far the glove's own
measurements departed from that replay (issue 19's divergence).

The simulation runs the same task (grasp, object, the trial's seed for its placement) on a
given hand (a patient's identified hand; the default one otherwise) and receives, period by
period, exactly the commands the glove received. Where the hand in the glove is the hand the
simulation models, the two trajectories stay close; a hand that changed since it was
identified, or a glove that wears, makes them part. The figure per actuator is the RMS
difference of measured position (m; rad for the thumb's CMC) and force (N; N·m) over the
periods both have.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from glove.device import ACTUATORS, N_ACTUATORS, Command, GraspTask
from glove.params import GloveParams
from sim.device import SimDevice
from sim.model import PatientProfile


@dataclass(frozen=True)
class Replay:
    """The simulation's measured position and force after each replayed command, shape
    (n, 6) in ACTUATORS order, with the hand it simulated."""

    position: np.ndarray
    force: np.ndarray
    hand: PatientProfile


@dataclass(frozen=True)
class Divergence:
    """RMS difference per actuator between the glove and its replay over `n_samples`
    periods: position in m (rad for thumb_cmc), force in N (N·m for thumb_cmc)."""

    n_samples: int
    position_rms: tuple[float, ...]
    force_rms: tuple[float, ...]

    def __post_init__(self) -> None:
        if self.n_samples < 1:
            raise ValueError(f"n_samples must be >= 1, got {self.n_samples}")
        for name in ("position_rms", "force_rms"):
            values = getattr(self, name)
            if len(values) != N_ACTUATORS:
                raise ValueError(f"{name} must have {N_ACTUATORS} entries, got {len(values)}")
            if not all(math.isfinite(x) and x >= 0 for x in values):
                raise ValueError(f"{name} must be finite and >= 0, got {values}")

    def by_actuator(self) -> dict[str, tuple[float, float]]:
        return {a: (p, f) for a, p, f in zip(ACTUATORS, self.position_rms, self.force_rms,
                                            strict=True)}


def replay_commands(task: GraspTask, commands: Sequence[Command],
                    hand: PatientProfile | None = None,
                    params: GloveParams | None = None) -> Replay:
    """Reset the simulated glove on `task` with `hand` and send `commands`, one a period."""
    if not commands:
        raise ValueError("commands must hold at least one command, got none")
    for i, c in enumerate(commands):
        if not isinstance(c, Command):
            raise ValueError(f"commands[{i}] must be a Command, got {type(c).__name__}")
    device = SimDevice(params, patient=hand)
    try:
        device.reset(task)
        position = np.empty((len(commands), N_ACTUATORS))
        force = np.empty((len(commands), N_ACTUATORS))
        for i, cmd in enumerate(commands):
            obs = device.step(cmd)
            position[i], force[i] = obs.position, obs.force
        return Replay(position, force, device.hand)
    finally:
        device.close()


def divergence(position: np.ndarray, force: np.ndarray, replay: Replay) -> Divergence:
    """RMS difference between the glove's measured (n, 6) `position` and `force` and the
    replay's, over the periods both have."""
    position, force = np.asarray(position, float), np.asarray(force, float)
    if position.shape != force.shape or position.ndim != 2 or position.shape[1] != N_ACTUATORS:
        raise ValueError(f"position and force must both have shape (n, {N_ACTUATORS}), got "
                         f"{position.shape} and {force.shape}")
    n = min(len(position), len(replay.position))
    if n < 1:
        raise ValueError("the glove's samples and the replay share no period")
    if not (np.isfinite(position[:n]).all() and np.isfinite(force[:n]).all()):
        raise ValueError("the glove's position and force must be finite")

    def rms(a: np.ndarray, b: np.ndarray) -> tuple[float, ...]:
        return tuple(float(x) for x in np.sqrt(np.mean((a[:n] - b[:n]) ** 2, axis=0)))

    return Divergence(n, rms(position, replay.position), rms(force, replay.force))
