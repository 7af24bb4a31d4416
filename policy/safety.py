"""Safety limits the grasp runner enforces on every command and observation.

The firmware enforces its own limits too (DESIGN.md: safety twice); these are the host's.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from scipy import signal

from glove.device import ACTUATORS, LINEAR, STOP_FAULTS, Command, Fault, Mode, Observation
from glove.limits import force_unit, limits_of
from glove.params import GloveParams
from glove.protocol import F32_MAX


@dataclass(frozen=True)
class SafetyLimits:
    """Per-actuator limits in ACTUATORS order (N or N·m; m or rad)."""

    force_max: tuple[float, ...]
    position_min: tuple[float, ...]
    position_max: tuple[float, ...]
    measured_force_margin: float = 1.25
    """Stop when a measured force exceeds its limit x this; `for_device` derives it from the
    glove (`measured_force_margin`)."""

    @staticmethod
    def for_device(params: GloveParams, patient_force_max: tuple[float, ...] | None = None,
                   patient_range_frac: tuple[float, ...] | None = None) -> SafetyLimits:
        """The device's limits, lowered (never raised) by a patient's force limits and range
        of motion (per actuator, the largest fraction of its stroke the glove may close)."""
        lim = limits_of(params)
        dev = lim.force_max
        position_max = lim.position_max
        if patient_range_frac is not None:
            if len(patient_range_frac) != len(ACTUATORS):
                raise ValueError(f"patient range limits must have {len(ACTUATORS)} entries")
            for name, f in zip(ACTUATORS, patient_range_frac, strict=True):
                if not (math.isfinite(f) and 0 <= f <= 1):
                    raise ValueError(f"patient range limit for {name} must be in [0, 1] of "
                                     f"its stroke, got {f}")
            position_max = tuple(lo + f * (hi - lo) for lo, hi, f in zip(
                lim.position_min, lim.position_max, patient_range_frac, strict=True))
        if patient_force_max is not None:
            if len(patient_force_max) != len(ACTUATORS):
                raise ValueError(f"patient force limits must have {len(ACTUATORS)} entries")
            for name, p, d in zip(ACTUATORS, patient_force_max, dev, strict=True):
                if not math.isfinite(p) or p < 0:
                    raise ValueError(f"patient force limit for {name} must be >= 0, got {p}")
                if p > d:
                    raise ValueError(f"patient force limit for {name} ({p}) exceeds the "
                                     f"device's {d}")
            dev = tuple(patient_force_max)
        return SafetyLimits(force_max=dev, position_min=lim.position_min,
                            position_max=position_max,
                            measured_force_margin=measured_force_margin(params))


def estimate_peak_gain(params: GloveParams) -> float:
    """The most the firmware's force estimate can read above a current that stays within
    [0, c]: c x the sum of the positive samples of its low-pass's impulse response (the
    Butterworth of `sensors.current_filter_order` and `current_filter_cutoff_hz` at
    `current_loop_hz`, as the firmware designs it). For the 5th-order 2 Hz filter at
    100 Hz it is 1.197, against the 1.128 of a step: the estimate rings above what the
    motor did."""
    s = params.sensors
    rate_hz = s.current_loop_hz
    sos = signal.butter(s.current_filter_order, s.current_filter_cutoff_hz, fs=rate_hz,
                        output="sos")
    impulse = np.zeros(int(30 * rate_hz / s.current_filter_cutoff_hz))
    impulse[0] = 1.0
    h = signal.sosfilt(sos, impulse)
    return float(h[h > 0].sum())


def measured_force_margin(params: GloveParams) -> float:
    """How far above its limit a measured force may read before the runner stops the glove.
    The firmware holds a digit's current within (1 + actuators.force_current_margin) x what
    the limit takes, and reports the force through its low-pass (`estimate_peak_gain`); an
    estimate above both cannot come from the capped motor: the cap failed, or something else
    drives the digit. (A fixed 1.25 lay inside the filter's ringing over a capped contact:
    at a new patient's limits a glue-jar grasp read 8.15 N over a 6.5 N limit, 1.254 x, and
    was stopped for a force the motor never applied.)"""
    return (1.0 + params.actuators.force_current_margin) * estimate_peak_gain(params)


@runtime_checkable
class AcceptsForceLimits(Protocol):
    """A controller that shapes its output to the patient's force limits: the grasp runner
    (and the evaluator) give it the limits in force before each trial, so none of its legal
    outputs is refused; the runner's `check_command` stays the second line of defence."""

    def set_force_limits(self, force_max: tuple[float, ...]) -> None:
        """The largest force (N) or torque (N·m) of each actuator, ACTUATORS order."""
        ...


def checked_force_limits(force_max: tuple[float, ...] | list[float],
                         device_max: tuple[float, ...]) -> tuple[float, ...]:
    """`force_max` as a tuple, refused unless it has one finite entry per actuator within
    [0, the device's maximum]."""
    if len(force_max) != len(ACTUATORS):
        raise ValueError(f"force limits must have {len(ACTUATORS)} entries (ACTUATORS "
                         f"order), got {len(force_max)}")
    for name, p, d in zip(ACTUATORS, force_max, device_max, strict=True):
        if not (math.isfinite(p) and 0 <= p <= d + 1e-9):
            raise ValueError(f"force limit for {name} must be in [0, {d:.4g}], got {p}")
    return tuple(float(p) for p in force_max)


VIOLATION_KINDS = ("bad_command", "over_force", "over_position", "device_fault", "device",
                   "plant_fault", "software")
"""What can stop a trial for safety: a refused command, a measured force or position out of
its limits, a fault the glove reports, a device (link) error, a simulated plant whose
physics blew up (`glove.device.PlantFaultError`: the episode is void, no glove's doing), an
error in the station's own software that the grasp runner caught (a bug)."""


@dataclass(frozen=True)
class Violation:
    """Why the runner stopped a trial for safety: `detail` is the technical line that is
    stored; the other fields are the facts a sentence for the therapist is made of
    (app/words.py). `quantity` is what `value` and `limit` measure: "force" (N, or N·m for
    the thumb's rotation), "position" (m, or rad), or "" where they do not apply."""

    kind: str
    detail: str
    actuator: int | None = None     # index into ACTUATORS
    quantity: str = ""
    value: float | None = None
    limit: float | None = None      # the bound that `value` crossed
    faults: int = 0                 # Fault bits, for device_fault

    def __post_init__(self) -> None:
        if self.kind not in VIOLATION_KINDS:
            raise ValueError(f"Violation.kind must be one of {', '.join(VIOLATION_KINDS)}, "
                             f"got {self.kind!r}")
        if self.actuator is not None and not 0 <= self.actuator < len(ACTUATORS):
            raise ValueError(f"Violation.actuator must index ACTUATORS, got {self.actuator}")
        if self.quantity not in ("", "force", "position"):
            raise ValueError(f"Violation.quantity must be '', 'force' or 'position', got "
                             f"{self.quantity!r}")

    @property
    def void(self) -> bool:
        """The device's simulated physics blew up (`glove.device.PlantFaultError`): what it
        stopped tells nothing about the grasp, the hand or the glove."""
        return self.kind == "plant_fault"


def _outside(value: float, low: float, high: float) -> float:
    """The bound of [low, high] that `value` crossed."""
    return low if value < low else high


def check_command(cmd: Command, limits: SafetyLimits) -> Violation | None:
    """A command the runner refuses: NaN or out-of-range force or position setpoints, and
    in any mode a value the wire's float32 cannot carry."""
    for i, sp in enumerate(cmd.setpoints):
        name = ACTUATORS[i]
        if not math.isfinite(sp.value):
            return Violation("bad_command", f"{name}: non-finite setpoint {sp.value}",
                             actuator=i)
        if abs(sp.value) > F32_MAX:
            return Violation("bad_command", f"{name}: setpoint {sp.value:.4g} beyond the "
                                            f"wire's float32 range", actuator=i)
        if sp.mode == Mode.FORCE and not 0.0 <= sp.value <= limits.force_max[i] + 1e-9:
            unit = force_unit(i)
            return Violation("bad_command", f"{name}: force {sp.value:.4g} {unit} outside "
                                            f"[0, {limits.force_max[i]:.4g}]",
                             actuator=i, quantity="force", value=sp.value,
                             limit=_outside(sp.value, 0.0, limits.force_max[i]))
        if sp.mode == Mode.POSITION and not (
                limits.position_min[i] - 1e-9 <= sp.value <= limits.position_max[i] + 1e-9):
            return Violation("bad_command", f"{name}: position {sp.value:.4g} outside "
                                            f"[{limits.position_min[i]:.4g}, "
                                            f"{limits.position_max[i]:.4g}]",
                             actuator=i, quantity="position", value=sp.value,
                             limit=_outside(sp.value, limits.position_min[i],
                                            limits.position_max[i]))
    return None


def finger_over_limit(force: tuple[float, ...] | list[float], limits: SafetyLimits) -> float:
    """The largest of the linear digits' measured forces, each over its own limit (1: at
    it; 0 where none pushes; inf where a digit whose limit is 0 pushes): what a trial's
    peak is said against (`app.words.peak_force_words`)."""
    worst = 0.0
    for i in LINEAR:
        f, lim = float(force[i]), limits.force_max[i]
        if f > 0:
            worst = max(worst, f / lim if lim > 0 else math.inf)
    return worst


def check_observation(obs: Observation, limits: SafetyLimits) -> Violation | None:
    """Measured state that calls for a safe stop."""
    if obs.faults & STOP_FAULTS:
        return Violation("device_fault", f"device reports {Fault(obs.faults & STOP_FAULTS)!r}",
                         faults=int(obs.faults & STOP_FAULTS))
    for i, (f, p) in enumerate(zip(obs.force, obs.position, strict=True)):
        name = ACTUATORS[i]
        if f > limits.force_max[i] * limits.measured_force_margin:
            return Violation("over_force", f"{name}: measured {f:.4g} above limit "
                                           f"{limits.force_max[i]:.4g}",
                             actuator=i, quantity="force", value=f, limit=limits.force_max[i])
        span = limits.position_max[i] - limits.position_min[i]
        if not (limits.position_min[i] - 0.05 * span <= p <= limits.position_max[i] + 0.05 * span):
            return Violation("over_position", f"{name}: position {p:.4g} outside "
                                              f"[{limits.position_min[i]:.4g}, "
                                              f"{limits.position_max[i]:.4g}]",
                             actuator=i, quantity="position", value=p,
                             limit=_outside(p, limits.position_min[i], limits.position_max[i]))
    return None
