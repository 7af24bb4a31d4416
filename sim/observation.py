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

Values outside a range are clipped. The ranges are `glove.limits.DeviceLimits`'.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from glove.device import FINGERTIP_SENSORS, N_ACTUATORS, Observation
from glove.grasps import GRASP_TYPES
from glove.limits import DeviceLimits, limits_of
from glove.params import GloveParams

N_PHYSICAL = 3 * N_ACTUATORS + len(FINGERTIP_SENSORS)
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
    r = _compute_ranges(limits_of(params))
    _CACHE[id(params)] = (params, r)
    return r


def _compute_ranges(lim: DeviceLimits) -> ObsRanges:
    speed = np.array(lim.speed_max)
    low = np.concatenate([lim.position_min, np.zeros(N_ACTUATORS), -speed,
                          np.zeros(len(FINGERTIP_SENSORS))])
    high = np.concatenate([lim.position_max, lim.force_max, speed,
                           [lim.fsr_force_max_n] * len(FINGERTIP_SENSORS)])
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
