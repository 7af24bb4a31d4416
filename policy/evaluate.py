"""Evaluate any controller on the grasp environment: N randomized episodes per object.

A controller is anything with `__call__(obs: np.ndarray) -> action` and optionally
`reset()` (called at the start of every episode). Episodes are seeded from `seed` so two
evaluations with the same seed see the same objects.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from glove.device import ROTARY
from sim.env import GraspEnv, GraspEnvCfg
from sim.objects import OBJECT_NAMES, object_spec

Controller = Callable[[np.ndarray], Any]


@dataclass(frozen=True)
class ObjectResult:
    object: str
    grasp: str
    episodes: int
    success_rate: float
    mean_peak_force_n: float
    """Mean over episodes of the largest linear actuator force (N)."""
    mean_slip_m: float
    """Mean over episodes of the largest slip (object drop relative to the hand)."""
    mean_force_rate_n_s: float
    """Force smoothness: mean |dF/dt| over steps and linear actuators (N/s)."""
    mean_return: float


@dataclass(frozen=True)
class EvaluationResult:
    controller: str
    seed: int
    episodes_per_object: int
    objects: tuple[ObjectResult, ...]
    actuators: str
    """The sim's actuator model (sim.model.ACTUATOR_MODELS) the episodes ran with."""

    @property
    def mean_success(self) -> float:
        return float(np.mean([o.success_rate for o in self.objects]))

    def to_dict(self) -> dict[str, Any]:
        return {"controller": self.controller, "actuators": self.actuators, "seed": self.seed,
                "episodes_per_object": self.episodes_per_object,
                "mean_success_rate": self.mean_success,
                "objects": {o.object: asdict(o) for o in self.objects}}


def run_episode(env: GraspEnv, controller: Controller, seed: int, obj: str
                ) -> dict[str, float]:
    if hasattr(controller, "reset"):
        controller.reset()
    obs, info = env.reset(seed=seed, options={"object": obj})
    peak, slip, rates, ret, success = 0.0, 0.0, [], 0.0, False
    while True:
        obs, r, term, trunc, info = env.step(np.asarray(controller(obs), dtype=np.float32))
        ret += r
        peak = max(peak, float(np.max(info["force"][:ROTARY])))
        slip = max(slip, float(info["slip_m"]))
        rates.append(float(np.mean(np.abs(info["force_rate_n_s"]))))
        if term or trunc:
            success = bool(info["is_success"])
            break
    return {"success": float(success), "peak": peak, "slip": slip,
            "rate": float(np.mean(rates)), "return": ret}


def evaluate(controller: Controller, episodes: int = 10, seed: int = 0,
             objects: Sequence[str] | None = None, cfg: GraspEnvCfg | None = None,
             name: str = "controller") -> EvaluationResult:
    """Per-object success rate, peak force, slip and force smoothness over `episodes`."""
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    objects = tuple(objects) if objects else OBJECT_NAMES
    for o in objects:
        object_spec(o)
    env = GraspEnv(cfg)
    results = []
    for obj in objects:
        # Seeds depend on the object, not on which others are evaluated with it.
        k = OBJECT_NAMES.index(obj)
        eps = [run_episode(env, controller, seed + 1000 * k + i, obj) for i in range(episodes)]
        results.append(ObjectResult(
            object=obj, grasp=object_spec(obj).grasp, episodes=episodes,
            success_rate=float(np.mean([e["success"] for e in eps])),
            mean_peak_force_n=float(np.mean([e["peak"] for e in eps])),
            mean_slip_m=float(np.mean([e["slip"] for e in eps])),
            mean_force_rate_n_s=float(np.mean([e["rate"] for e in eps])),
            mean_return=float(np.mean([e["return"] for e in eps]))))
    env.close()
    return EvaluationResult(name, seed, episodes, tuple(results), env.cfg.sim.actuators)


def format_table(result: EvaluationResult) -> str:
    rows = [f"{'object':<13} {'grasp':<9} {'success':>8} {'peak F (N)':>10} "
            f"{'slip (mm)':>9} {'|dF/dt| (N/s)':>13}"]
    for o in result.objects:
        rows.append(f"{o.object:<13} {o.grasp:<9} {o.success_rate:>8.0%} "
                    f"{o.mean_peak_force_n:>10.2f} {o.mean_slip_m * 1e3:>9.1f} "
                    f"{o.mean_force_rate_n_s:>13.2f}")
    rows.append(f"{'mean':<23} {result.mean_success:>8.0%}")
    return "\n".join(rows)
