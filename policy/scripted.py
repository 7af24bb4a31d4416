"""Scripted baseline: close every force-controlled digit until it touches, then hold a
constant force per digit. The floor every learned policy must beat.

It reads only the normalized observation (as a learned policy does): a digit counts as in
contact once its actuator has stopped (speed near zero) after moving, or when its
fingertip sensor (thumb, index) reads a force.

Its forces are fractions of the device's maxima, clamped to the patient's force limits when
it is given them (`set_force_limits`; the runner and the evaluator do): with the device's
limits it is the max-force baseline, with a patient's it squeezes at the patient's maximum.
Its action is in the space the environment maps into the patient's limits.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from glove.device import ACTUATORS, FINGERTIP_SENSORS, LINEAR, N_ACTUATORS, ROTARY
from glove.grasps import GRASP_TYPES, grasp_type
from glove.limits import limits_of
from glove.params import GloveParams, default_params
from policy.safety import checked_force_limits
from sim.observation import N_PHYSICAL, ObsRanges

# The actuators of the digits that carry a fingertip sensor (thumb, index).
_FSR_DIGITS = [ACTUATORS.index(s) for s in FINGERTIP_SENSORS]


@dataclass(frozen=True)
class ScriptedCfg:
    """Forces as fractions of each actuator's maximum (13 N, 0.35 N·m)."""

    close_fraction: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    """While closing: full force, the fastest the 1300 N/(m/s) damping allows (10 mm/s)."""
    hold_fraction: tuple[float, ...] = (1.0, 1.0, 1.0, 1.0, 1.0, 1.0)
    """After contact: the constant holding force."""
    thumb_delay_steps: int = 3
    """The thumb CMC waits this many control steps so the fingers reach the object first."""
    spread_guard_m: float = 0.003
    """A finger not yet in contact that runs this far ahead of the least-closed
    force-controlled finger eases off (the environment ends the episode at 4 mm)."""
    ease_fraction: float = 0.25
    """Force of an eased finger: about what holds it against the hand's passive stiffness."""


class ScriptedController:
    """`__call__(obs) -> action` in the environment's [-1, 1] action space."""

    def __init__(self, cfg: ScriptedCfg | None = None, params: GloveParams | None = None
                 ) -> None:
        """params: the glove the observations come from (its stroke ranges undo the
        normalization); the packaged parameters when None."""
        self.cfg = cfg or ScriptedCfg()
        self._close = np.asarray(self.cfg.close_fraction, dtype=float)
        self._hold = np.asarray(self.cfg.hold_fraction, dtype=float)
        params = params or default_params()
        self._ranges = ObsRanges.of(params)
        self._device_max = limits_of(params).force_max
        self._cap = np.ones(N_ACTUATORS)
        self.reset()

    def set_force_limits(self, force_max: tuple[float, ...]) -> None:
        """Clamp every force to these limits (N, N·m; the patient's); the action then maps
        into them (fraction of each limit), as the environment and the runner apply it."""
        fmax = np.array(checked_force_limits(force_max, self._device_max))
        self._cap = fmax / np.array(self._device_max)

    def reset(self) -> None:
        self._t = 0
        self._contact = np.zeros(N_ACTUATORS, dtype=bool)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        obs = np.asarray(obs, dtype=float)
        speed = obs[2 * N_ACTUATORS:3 * N_ACTUATORS] * 2.0 - 1.0   # back to [-1, 1]
        fsr = obs[3 * N_ACTUATORS:N_PHYSICAL]
        grasp = GRASP_TYPES[int(np.argmax(obs[N_PHYSICAL:]))]
        if self._t > 2:
            self._contact |= np.abs(speed) < 0.02
        self._contact[_FSR_DIGITS] |= fsr > 0.02
        frac = np.where(self._contact, self._hold, self._close)
        # Spread guard over the force-controlled fingers (index..little).
        fingers = [i for i in LINEAR[1:] if grasp_type(grasp).force_mask[i]]
        if len(fingers) > 1:
            pos = obs[:ROTARY] * self._ranges.span[:ROTARY] + self._ranges.low[:ROTARY]
            lead = pos[fingers] - pos[fingers].min()
            for i, ahead in zip(fingers, lead, strict=True):
                if not self._contact[i] and ahead > self.cfg.spread_guard_m:
                    frac[i] = self.cfg.ease_fraction
        if self._t < self.cfg.thumb_delay_steps:
            frac[ROTARY] = 0.0
        self._t += 1
        # A fraction of the device's maximum, clamped to the patient's, as a fraction of it.
        cap = self._cap
        of_limit = np.divide(np.minimum(frac, cap), cap, out=np.zeros(N_ACTUATORS),
                             where=cap > 0)
        return (2.0 * of_limit - 1.0).astype(np.float32)
