"""How much force a grasp needs: the hold phase's force and ripple, and the minimum holding
force of an episode.

The minimum holding force of an episode is the smallest constant force, the same on every
closing digit, that holds the object under the strict success rule (`sim.outcome`). It is
found by bisection (in log force, so that 0.1 N and 10 N are resolved alike) over episodes
with the same seed, so the same object size, mass, placement, friction, hand and sensor noise:
each probe closes as the scripted baseline does (the device's full force until a digit
touches) and then holds every force-controlled actuator at the probe's fraction of its
device maximum (linear digits: fraction × 13 N, the thumb CMC: fraction × 0.35 N·m). The
probes run at the device's limits, not the patient's, so that a need beyond the patient's
limits shows as such (`beyond_limits`). Digits the grasp type holds in position (lateral and
tip grasps: middle, ring, little) keep their position loop, so where they carry the object
the minimum holding force of the force-controlled digits can be far below its weight's
need (0.1-0.2 N for the heavy box and the bowl). Bisection assumes that a grasp that holds at some
force holds at every larger one; the result is the smallest probe that held (an upper bound
within `MinHoldCfg.iterations`' resolution).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from glove.device import LINEAR
from glove.grasps import grasp_type
from policy.scripted import ScriptedCfg, ScriptedController
from sim.env import GraspEnv, GraspEnvCfg


def closing_digits(grasp: str) -> np.ndarray:
    """Indices (ACTUATORS order) of the linear actuators the grasp type force-controls."""
    mask = grasp_type(grasp).force_mask
    return np.array([i for i in LINEAR if mask[i]], dtype=int)


def hold_stats(forces_n: np.ndarray, digits: np.ndarray, hold_steps: int
               ) -> tuple[float, float]:
    """Mean force (N) over the closing `digits` and the last `hold_steps` control steps of
    `forces_n` (steps × actuators), and the ripple: each digit's std over mean in those
    steps, averaged over the digits (0 for a digit that pushes nothing)."""
    if hold_steps < 2 or len(forces_n) < hold_steps:
        raise ValueError(f"the hold needs at least 2 steps and forces_n at least hold_steps "
                         f"({hold_steps}) rows, got {len(forces_n)}")
    f = np.asarray(forces_n, dtype=float)[-hold_steps:, digits]
    mean = f.mean(axis=0)
    std = f.std(axis=0)
    ripple = np.divide(std, mean, out=np.zeros_like(mean), where=mean > 1e-6)
    return float(mean.mean()), float(ripple.mean())


class ConstantForceController(ScriptedController):
    """The scripted baseline's closing, then a constant `fraction` of each force-controlled
    actuator's device maximum once its digit touches (the minimum holding force's probe)."""

    def __init__(self, fraction: float, params=None) -> None:  # noqa: ANN001 - GloveParams
        if not (math.isfinite(fraction) and 0 <= fraction <= 1):
            raise ValueError(f"fraction must be in [0, 1], got {fraction}")
        super().__init__(ScriptedCfg(hold_fraction=(fraction,) * 6), params)
        self.fraction = fraction


@dataclass(frozen=True)
class MinHoldCfg:
    """The bisection's bracket and resolution."""

    fraction_low: float = 1 / 128
    """Smallest probe: 1/128 of the device maximum (0.10 N on a linear digit)."""
    iterations: int = 5
    """Bisection steps in log force after the probe at the device maximum: the bracket
    shrinks to 128^(1/32), about 16 %."""


@dataclass(frozen=True)
class MinHold:
    """The minimum holding force of one episode."""

    force_n: float | None
    """Smallest constant linear-digit force that held (N); None: not even the device
    maximum held."""
    fraction: float | None
    """The same as a fraction of the device maximum."""
    beyond_limits: bool
    """It lies above the patient's limit of some force-controlled actuator (False when the
    device maximum did not hold: no constant force holds, see `held_at_max`)."""
    probes: int

    @property
    def held_at_max(self) -> bool:
        """The device maximum held the object (so some constant force does)."""
        return self.force_n is not None


def _held(env: GraspEnv, fraction: float, seed: int, obj: str) -> bool:
    ctrl = ConstantForceController(fraction, env.params)
    obs, _ = env.reset(seed=seed, options={"object": obj})
    ctrl.set_force_limits(env.force_limits)
    while True:
        obs, _, term, trunc, info = env.step(ctrl(obs))
        if term or trunc:
            return bool(info["is_success"])


def probe_env(cfg: GraspEnvCfg | None = None) -> GraspEnv:
    """An environment for the probes: `cfg`'s episodes with the patient's limits at the
    device's (the suite's other draws are unchanged: the limits are drawn last)."""
    cfg = cfg or GraspEnvCfg()
    return GraspEnv(replace(cfg, suite=replace(cfg.suite, patient_limit_fraction=(1.0, 1.0))))


def min_holding_force(env: GraspEnv, seed: int, obj: str,
                      patient_limits: tuple[float, ...], cfg: MinHoldCfg | None = None
                      ) -> MinHold:
    """The minimum holding force of episode `seed` of `obj` on `env` (a `probe_env`), and
    whether it lies beyond `patient_limits` (N, N·m; that episode's)."""
    cfg = cfg or MinHoldCfg()
    if not 0 < cfg.fraction_low < 1 or cfg.iterations < 0:
        raise ValueError(f"MinHoldCfg needs 0 < fraction_low < 1 and iterations >= 0, got "
                         f"{cfg}")
    dev = np.array(env.limits.force_max)
    if not _held(env, 1.0, seed, obj):
        return MinHold(None, None, False, 1)
    lo, hi, probes = math.log(cfg.fraction_low), 0.0, 1
    for _ in range(cfg.iterations):
        mid = 0.5 * (lo + hi)
        probes += 1
        if _held(env, math.exp(mid), seed, obj):
            hi = mid
        else:
            lo = mid
    frac = math.exp(hi)
    mask = np.array(grasp_type(env.grasp).force_mask)
    beyond = bool(np.any((frac * dev > np.array(patient_limits) + 1e-9) & mask))
    return MinHold(float(frac * dev[LINEAR[0]]), frac, beyond, probes)
