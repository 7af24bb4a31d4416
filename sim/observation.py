"""Observation normalization to [0, 1] from known physical ranges (paper Sec. 4.2.2).

One pure function maps a device `Observation` (SI units, sim or hardware) to the policy's
vector, so the grasp runner normalizes hardware data exactly as the environment does.

| index | value                                   | unit  | 0 maps from   | 1 maps from      |
|-------|-----------------------------------------|-------|---------------|------------------|
| 0-4   | stroke of thumb, index, middle, ring, little | m | 0             | digit's max stroke (kinematics) |
| 5     | thumb CMC angle                         | rad   | CMC range low | CMC range high   |
| 6-10  | linear actuator force                   | N     | 0             | 13 N             |
| 11    | thumb CMC torque                        | N·m   | 0             | 0.35 N·m         |
| 12-16 | linear actuator speed                   | m/s   | -v_max        | +v_max (20 mm/s) |
| 17    | thumb CMC speed                         | rad/s | -w_max        | +w_max (60 deg/s)|
| 18-19 | thumb, index fingertip force (FSR)      | N     | 0             | 4 N              |
| 20-24 | grasp type one-hot (cylinder, sphere, tripod, lateral, tip) | - |     |                  |

Values outside a range are clipped.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from glove.device import N_ACTUATORS, Observation
from glove.grasps import GRASP_TYPES
from glove.kinematics import stroke_range
from glove.params import DIGITS, GloveParams

N_PHYSICAL = 3 * N_ACTUATORS + 2
OBS_SIZE = N_PHYSICAL + len(GRASP_TYPES)


@dataclass(frozen=True)
class ObsRanges:
    """Lower bound and span of each physical observation entry (SI)."""

    low: np.ndarray
    span: np.ndarray

    @staticmethod
    def of(params: GloveParams) -> ObsRanges:
        return _ranges(params)


_CACHE: dict[int, tuple[GloveParams, ObsRanges]] = {}


def _ranges(params: GloveParams) -> ObsRanges:
    hit = _CACHE.get(id(params))
    if hit is not None and hit[0] is params:
        return hit[1]
    r = _compute_ranges(params)
    _CACHE[id(params)] = (params, r)
    return r


def _compute_ranges(params: GloveParams) -> ObsRanges:
    act, sen = params.actuators, params.sensors
    strokes = [stroke_range(params.digit(d), params.joint_limits).max_mm * 1e-3 for d in DIGITS]
    c_lo, c_hi = params.thumb_cmc.c1_range_rad
    v, w = act.linear_speed_max_mm_s * 1e-3, act.rotary_speed_max_rad_s
    low = np.array([0.0] * 5 + [c_lo] + [0.0] * 6 + [-v] * 5 + [-w] + [0.0, 0.0])
    high = np.array(strokes + [c_hi] + [act.linear_force_max_n] * 5
                    + [act.rotary_torque_max_nm] + [v] * 5 + [w]
                    + [sen.fsr_force_max_n] * 2)
    return ObsRanges(low, high - low)


def normalize_arrays(ranges: ObsRanges, position: np.ndarray, force: np.ndarray,
                     speed: np.ndarray, fingertip_n: np.ndarray, grasp_index: int,
                     out: np.ndarray | None = None) -> np.ndarray:
    """The observation vector from SI arrays (6, 6, 6, 2) and the grasp's index."""
    out = np.empty(OBS_SIZE, dtype=np.float32) if out is None else out
    raw = np.concatenate([position, force, speed, fingertip_n])
    np.clip((raw - ranges.low) / ranges.span, 0.0, 1.0, out=raw)
    out[:N_PHYSICAL] = raw
    out[N_PHYSICAL:] = 0.0
    out[N_PHYSICAL + grasp_index] = 1.0
    return out


def normalize_observation(obs: Observation, params: GloveParams, grasp: str) -> np.ndarray:
    """The policy's observation vector for a device observation and a grasp type."""
    if grasp not in GRASP_TYPES:
        raise ValueError(f"unknown grasp type {grasp!r}; expected one of {', '.join(GRASP_TYPES)}")
    return normalize_arrays(_ranges(params), np.asarray(obs.position), np.asarray(obs.force),
                            np.asarray(obs.speed), np.asarray(obs.fingertip_force_n),
                            GRASP_TYPES.index(grasp))
