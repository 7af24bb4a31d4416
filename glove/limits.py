"""The device's limits and rates in one table, derived from its two sources of truth.

`glove/data/glove_params.toml` (via `glove.params` and `glove.kinematics`) gives the force,
position and speed ranges per actuator and the loop rates; `firmware/protocol.json` (via
`glove.protocol`) gives the watchdog, the telemetry ceiling and the calibration-table
numbering. Everything that needs a maximum (the simulation, the observation ranges, the
policy's action scale, the runner's safety limits, the store's patient limits, the app and
the firmware's generated header) reads it from here:

    lim = limits_of(params)          # or default_limits() for the packaged parameters
    lim.force_max[ROTARY]            # 0.35 N·m
    lim.position_max[:ROTARY]        # strokes (m) of thumb..little

Vectors follow `glove.device.ACTUATORS`: the five linear digit actuators (N, m, m/s), then
the thumb CMC rotary actuator (N·m, rad, rad/s).
"""

from __future__ import annotations

from dataclasses import dataclass

from glove import protocol
from glove.device import LINEAR, N_ACTUATORS, ROTARY
from glove.kinematics import stroke_range
from glove.params import DIGITS, GloveParams, default_params

FORCE_UNITS: tuple[str, ...] = tuple("N·m" if i == ROTARY else "N" for i in range(N_ACTUATORS))
"""Unit of each actuator's force (ACTUATORS order): N for the digits, N·m for the CMC."""
POSITION_UNITS: tuple[str, ...] = tuple("rad" if i == ROTARY else "m" for i in range(N_ACTUATORS))
SPEED_UNITS: tuple[str, ...] = tuple("rad/s" if i == ROTARY else "m/s" for i in range(N_ACTUATORS))

TRIAL_S = 4.0
"""One grasp trial: the grasp environment's episode and the runner's default trial (40
control periods at 10 Hz: closing ~1-2 s, the lift, a 1 s hold). A design choice: the paper
ends an episode at "a predefined limit" (Sec. 4.2.3)."""


@dataclass(frozen=True)
class DeviceLimits:
    """Per-actuator ranges (ACTUATORS order) and the device's rates."""

    params_version: str
    force_max: tuple[float, ...]
    """N (linear, Sec. 4.2.2: 13 N) or N·m (thumb CMC: 0.35 N·m)."""
    position_min: tuple[float, ...]
    """m of stroke (linear: full extension, 0) or rad (thumb CMC range low)."""
    position_max: tuple[float, ...]
    """m of stroke (glove.kinematics.stroke_range, Eqs. 11-13) or rad (CMC range high)."""
    speed_max: tuple[float, ...]
    """m/s (lead-screw nut no-load speed) or rad/s (thenar motor)."""
    release_speed: tuple[float, ...]
    """m/s or rad/s of the safe release (Sec. 5.3). The paper gives one (linear) release
    speed; the rotary one keeps the same fraction of full speed."""
    fsr_force_max_n: float
    """Fingertip FSR range (FSR-402, 0-4 N)."""
    control_hz: float
    """Firmware current loop (Sec. 3.2.1: 100 Hz)."""
    telemetry_hz: float
    """Telemetry and commands (Sec. 3.2.1: 10 Hz): the host's control rate."""
    telemetry_hz_max: int
    """The highest telemetry rate the protocol allows."""
    heartbeat_timeout_s: float
    """The firmware releases after this long without a valid command."""
    cal_table_actuator_first: int
    """CAL_TABLE target of the first actuator's current table (then ACTUATORS order)."""
    cal_table_fsr_first: int
    """CAL_TABLE target of the first FSR's table (then FINGERTIP_SENSORS order)."""

    @property
    def control_period_s(self) -> float:
        """The host's control period, one telemetry period (0.1 s)."""
        return 1.0 / self.telemetry_hz

    @property
    def linear_force_max_n(self) -> float:
        return self.force_max[0]

    @property
    def rotary_torque_max_nm(self) -> float:
        return self.force_max[ROTARY]

    @property
    def stroke_max_m(self) -> tuple[float, ...]:
        """Full stroke (m) of each digit's linear actuator, thumb..little."""
        return self.position_max[:ROTARY]


def force_unit(axis: int) -> str:
    """"N" (linear actuator) or "N·m" (the thumb CMC)."""
    return FORCE_UNITS[axis]


def compute_limits(params: GloveParams) -> DeviceLimits:
    """The limits of a glove with these parameters (uncached; see `limits_of`)."""
    a, s = params.actuators, params.sensors
    cmc_lo, cmc_hi = params.thumb_cmc.c1_range_rad
    strokes_m = [stroke_range(params.digit(d), params.joint_limits).max_mm * 1e-3
                 for d in DIGITS]
    release_frac = a.release_speed_mm_s / a.linear_speed_max_mm_s
    spec = protocol.SPEC
    return DeviceLimits(
        params_version=params.version,
        force_max=(a.linear_force_max_n,) * len(LINEAR) + (a.rotary_torque_max_nm,),
        position_min=(0.0,) * len(LINEAR) + (cmc_lo,),
        position_max=(*strokes_m, cmc_hi),
        speed_max=(a.linear_speed_max_mm_s * 1e-3,) * len(LINEAR) + (a.rotary_speed_max_rad_s,),
        release_speed=((a.release_speed_mm_s * 1e-3,) * len(LINEAR)
                       + (release_frac * a.rotary_speed_max_rad_s,)),
        fsr_force_max_n=s.fsr_force_max_n,
        control_hz=s.current_loop_hz,
        telemetry_hz=s.telemetry_hz,
        telemetry_hz_max=spec.telemetry_hz_max,
        heartbeat_timeout_s=spec.heartbeat_timeout_s,
        cal_table_actuator_first=spec.cal_target_actuator_first,
        cal_table_fsr_first=spec.cal_target_fsr_first,
    )


_CACHE: dict[int, tuple[GloveParams, DeviceLimits]] = {}


def limits_of(params: GloveParams) -> DeviceLimits:
    """The limits of `params`, computed once per parameter object (GloveParams holds dicts,
    so it is not hashable: the cache keys on identity and keeps the object alive)."""
    hit = _CACHE.get(id(params))
    if hit is not None and hit[0] is params:
        return hit[1]
    lim = compute_limits(params)
    _CACHE[id(params)] = (params, lim)
    return lim


def default_limits() -> DeviceLimits:
    """The limits of the packaged parameters."""
    return limits_of(default_params())


__all__ = ["FORCE_UNITS", "POSITION_UNITS", "SPEED_UNITS", "TRIAL_S", "DeviceLimits", "compute_limits", "default_limits",
           "force_unit", "limits_of"]
