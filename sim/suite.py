"""Evaluation suites: what varies from one grasp episode to the next, over which ranges.

A suite is one frozen `SuiteCfg`; `draw_episode` turns it and an episode's random generator
into one `EpisodeDraw`, deterministically (the same seed, the same episode, whoever draws it:
the environment, the simulated glove, the physics emulator).

Two suites:

- `nominal`: today's episodes: the object's size and mass each ×0.85-1.15 (paper
  Sec. 4.1.1) and the firmware's sensor noise; the object sits at its placement spot, the
  patient's hand is `PatientProfile`'s and the patient's limits are the device's.
- `robust`: the nominal draws (the same numbers, drawn first from the same generator), then:

| what | range | why |
|---|---|---|
| placement offset, horizontal plane (world x, y) | ±8 mm power grasps, ±4 mm precision, uniform in the square | a therapist cannot place an object to the millimetre; a precision grasp's object is placed into the pinch with more care |
| yaw about world z | ±0.2 rad, boxes and the bowl (the bowl about its pinched rim) | a box or a bowl is set down turned a little; cylinders and balls are round |
| hand-object friction | ×0.85-1.15 | skin moisture and the sleeve's wear change friction by tens of % (Derler & Gerhardt 2012) |
| object mass | ×0.9-1.2 on top of the nominal ±15 % | a jar or bottle more or less full |
| passive finger stiffness | MCP 0.03-0.64 N·m/rad, log-uniform; PIP, DIP in `PatientProfile`'s proportion | healthy or flaccid hands about 0.03-0.05 up to 0.5-0.64 at Modified Ashworth 2-3 (Front. Bioeng. Biotechnol. 2020, doi 10.3389/fbioe.2020.592637); log-uniform so flaccid and spastic hands are drawn alike |
| the patient's force limits | 40-100 % of the device's, each actuator on its own | a therapist lowers each digit's limit for the patient's hand |

A placement that interpenetrates the hand at the start (after the thumb's preshape) is
redrawn from the same generator (`placement_tries` candidates, then the spot itself), so the
drawn offset never starts the object inside a finger. Sensor noise is the firmware's own (its
seed is drawn here); the suite is meant for firmware actuators (`SimCfg.actuators`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from glove.device import N_ACTUATORS
from sim.scene import EpisodeVariation

SUITES = ("nominal", "robust")
POWER_GRASPS = ("cylinder", "sphere")
YAW_OBJECTS = ("flat_box", "small_box", "heavy_box", "paper_bowl")


@dataclass(frozen=True)
class SuiteCfg:
    """The ranges one suite draws each episode from (factors are multipliers of nominal)."""

    name: str = "nominal"
    offset_power_m: float = 0.0
    """Placement offset, ± this in world x and y, for power grasps (cylinder, sphere)."""
    offset_precision_m: float = 0.0
    """Placement offset, ± this in world x and y, for precision grasps."""
    yaw_rad: float = 0.0
    """Turn about world z, ± this, of the boxes and the bowl (`YAW_OBJECTS`)."""
    friction_factor: tuple[float, float] = (1.0, 1.0)
    """Hand-object friction ×[low, high]."""
    mass_factor: tuple[float, float] = (1.0, 1.0)
    """Object mass ×[low, high], on top of the nominal ±15 % (`GraspEnvCfg.randomize_fraction`)."""
    mcp_stiffness_nm_per_rad: tuple[float, float] | None = None
    """MCP passive stiffness [low, high] N·m/rad, log-uniform; PIP and DIP scale with it as
    in `PatientProfile`'s defaults. None: the patient profile's own."""
    patient_limit_fraction: tuple[float, float] = (1.0, 1.0)
    """The patient's force limit of each actuator, ×[low, high] of the device's."""
    placement_tries: int = 8
    """Offsets drawn before falling back to the spot itself when each interpenetrates."""

    def validate(self) -> None:
        if self.name not in SUITES:
            raise ValueError(f"suite name must be one of {', '.join(SUITES)}, got "
                             f"{self.name!r}")
        for field_name in ("offset_power_m", "offset_precision_m", "yaw_rad"):
            v = getattr(self, field_name)
            if not (math.isfinite(v) and v >= 0):
                raise ValueError(f"suite {field_name} must be finite and >= 0, got {v}")
        ranges = {"friction_factor": self.friction_factor, "mass_factor": self.mass_factor,
                  "patient_limit_fraction": self.patient_limit_fraction}
        if self.mcp_stiffness_nm_per_rad is not None:
            ranges["mcp_stiffness_nm_per_rad"] = self.mcp_stiffness_nm_per_rad
        for field_name, (lo, hi) in ranges.items():
            if not (math.isfinite(lo) and math.isfinite(hi) and 0 < lo <= hi):
                raise ValueError(f"suite {field_name} must be finite with 0 < low <= high, "
                                 f"got ({lo}, {hi})")
        if self.patient_limit_fraction[1] > 1:
            raise ValueError(f"suite patient_limit_fraction must not exceed 1 (the device's "
                             f"limits), got {self.patient_limit_fraction}")
        if self.placement_tries < 1:
            raise ValueError(f"suite placement_tries must be >= 1, got {self.placement_tries}")


NOMINAL = SuiteCfg()
ROBUST = SuiteCfg(name="robust", offset_power_m=0.008, offset_precision_m=0.004, yaw_rad=0.2,
                  friction_factor=(0.85, 1.15), mass_factor=(0.9, 1.2),
                  mcp_stiffness_nm_per_rad=(0.03, 0.64), patient_limit_fraction=(0.4, 1.0))


def suite_named(name: str) -> SuiteCfg:
    """The suite called `name` (`SUITES`)."""
    if name == "nominal":
        return NOMINAL
    if name == "robust":
        return ROBUST
    raise ValueError(f"unknown suite {name!r}; expected one of {', '.join(SUITES)}")


@dataclass(frozen=True)
class EpisodeDraw:
    """One episode's draws. Offsets are candidates, in the order to try: the scene takes the
    first that does not interpenetrate the hand (the last is always the spot itself)."""

    size_scale: float
    mass_scale: float
    noise_seed: int
    placements: tuple[tuple[float, float, float], ...]
    """Candidate (dx m, dy m, yaw rad) in the world's horizontal plane."""
    friction_scale: float
    stiffness_scale: float
    """Passive finger stiffness × the patient profile's (1: the profile's own)."""
    limit_fraction: tuple[float, ...]
    """The patient's force limit of each actuator as a fraction of the device's."""

    def variation(self) -> EpisodeVariation:
        """What the scene varies at reset (`GraspScene.reset(variation=...)`)."""
        return EpisodeVariation(self.placements, self.friction_scale, self.stiffness_scale)

    def force_limits(self, device_force_max: tuple[float, ...]) -> tuple[float, ...]:
        """The patient's force limits (N, N·m) of this episode for the device's maxima."""
        return tuple(f * d for f, d in zip(self.limit_fraction, device_force_max,
                                           strict=True))


def draw_episode(suite: SuiteCfg, rng: np.random.Generator, object_name: str, grasp: str,
                 mcp_profile_nm_per_rad: float, randomize_fraction: float = 0.15
                 ) -> EpisodeDraw:
    """One episode's draws from `rng` (seeded with the episode seed). The first three draws
    are the nominal suite's (size and mass ×(1 ± randomize_fraction), paper Sec. 4.1.1, and
    the sensor-noise seed), so the nominal and robust episodes of a seed share them."""
    if not 0 <= randomize_fraction < 1:
        raise ValueError(f"randomize_fraction must be in [0, 1), got {randomize_fraction}")
    f = randomize_fraction
    s, k = rng.uniform(1 - f, 1 + f, size=2)
    noise = int(rng.integers(2**32))
    if suite.name == "nominal":
        return EpisodeDraw(float(s), float(k), noise, ((0.0, 0.0, 0.0),), 1.0, 1.0,
                           (1.0,) * N_ACTUATORS)
    half = suite.offset_power_m if grasp in POWER_GRASPS else suite.offset_precision_m
    yaw = suite.yaw_rad if object_name in YAW_OBJECTS else 0.0
    cand = rng.uniform(-1.0, 1.0, size=(suite.placement_tries, 3))
    placements = tuple((float(x * half), float(y * half), float(t * yaw)) for x, y, t in cand)
    friction = float(rng.uniform(*suite.friction_factor))
    mass = float(rng.uniform(*suite.mass_factor))
    stiff = 1.0
    if suite.mcp_stiffness_nm_per_rad is not None:
        lo, hi = suite.mcp_stiffness_nm_per_rad
        mcp = math.exp(float(rng.uniform(math.log(lo), math.log(hi))))
        stiff = mcp / mcp_profile_nm_per_rad if mcp_profile_nm_per_rad > 0 else 1.0
    limits = tuple(float(x) for x in rng.uniform(*suite.patient_limit_fraction,
                                                 size=N_ACTUATORS))
    return EpisodeDraw(float(s), float(k) * mass, noise, placements + ((0.0, 0.0, 0.0),),
                       friction, stiff, limits)
