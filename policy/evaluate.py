"""Evaluate any controller on the grasp environment: N randomized episodes per object.

A controller is anything with `__call__(obs: np.ndarray) -> action` and optionally
`reset()` (called at the start of every episode). Episodes are seeded from `seed` so two
evaluations with the same seed see the same objects.

`evaluate_on_device` runs the same episodes on a glove device that judges its grasps (the
physics emulator: `evaluate_on_emulator`), through the grasp runner as the app's "Run on
glove" does: the controller sees device observations normalized by `sim.observation` and its
actions become commands as the environment applies them (`policy.learned`), at the device's
real time. The environment's early ends (slip over 3 cm, fingers spread apart) are its own:
a device episode runs its whole trial, and the device's physics judges it.
"""

from __future__ import annotations

import time
from collections.abc import Callable, Sequence
from dataclasses import asdict, dataclass
from typing import TYPE_CHECKING, Any, Protocol, runtime_checkable

import numpy as np

from glove.device import ROTARY, GloveDevice, GraspTask, ReportsGraspOutcome
from glove.params import GloveParams, default_params
from policy.safety import AcceptsForceLimits
from sim.env import GraspEnv, GraspEnvCfg
from sim.objects import OBJECT_NAMES, object_spec

if TYPE_CHECKING:
    from policy.runner import Controller as RunnerController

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
    if isinstance(controller, AcceptsForceLimits):
        controller.set_force_limits(env.force_limits)   # the episode's patient limits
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


def episode_seed(seed: int, obj: str, i: int) -> int:
    """Episode i's seed for an object: it depends on the object, not on which others are
    evaluated with it."""
    return seed + 1000 * OBJECT_NAMES.index(obj) + i


def _objects(episodes: int, objects: Sequence[str] | None) -> tuple[str, ...]:
    if episodes < 1:
        raise ValueError(f"episodes must be >= 1, got {episodes}")
    names = tuple(objects) if objects else OBJECT_NAMES
    for o in names:
        object_spec(o)
    return names


def _object_result(obj: str, eps: list[dict[str, float]]) -> ObjectResult:
    return ObjectResult(
        object=obj, grasp=object_spec(obj).grasp, episodes=len(eps),
        success_rate=float(np.mean([e["success"] for e in eps])),
        mean_peak_force_n=float(np.mean([e["peak"] for e in eps])),
        mean_slip_m=float(np.mean([e["slip"] for e in eps])),
        mean_force_rate_n_s=float(np.mean([e["rate"] for e in eps])),
        mean_return=float(np.mean([e["return"] for e in eps])))


def evaluate(controller: Controller, episodes: int = 10, seed: int = 0,
             objects: Sequence[str] | None = None, cfg: GraspEnvCfg | None = None,
             name: str = "controller") -> EvaluationResult:
    """Per-object success rate, peak force, slip and force smoothness over `episodes`."""
    objects = _objects(episodes, objects)
    env = GraspEnv(cfg)
    results = []
    for obj in objects:
        eps = [run_episode(env, controller, episode_seed(seed, obj, i), obj)
               for i in range(episodes)]
        results.append(_object_result(obj, eps))
    env.close()
    return EvaluationResult(name, seed, episodes, tuple(results), env.cfg.sim.actuators)


# --- on a glove device --------------------------------------------------------------------

@runtime_checkable
class JudgesEpisodes(ReportsGraspOutcome, Protocol):
    """A device that judges its grasps and scores them as the environment does (the physics
    emulator's `PhysicsEmulatorDevice`)."""

    def episode_return(self) -> float | None: ...


@dataclass
class VectorPolicy:
    """An observation-vector controller (what `evaluate` takes) in the shape
    `policy.learned.LearnedController` drives: it normalizes device observations and turns
    actions into commands exactly as the environment does."""

    controller: Controller
    name: str
    version: str = "evaluated"

    def reset(self) -> None:
        if hasattr(self.controller, "reset"):
            self.controller.reset()

    def set_force_limits(self, force_max: tuple[float, ...]) -> None:
        """Passed on to a controller that shapes its output to the patient's limits."""
        if isinstance(self.controller, AcceptsForceLimits):
            self.controller.set_force_limits(force_max)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        return np.asarray(self.controller(obs), dtype=np.float32)


def runner_controller(controller: Controller, name: str,
                      params: GloveParams | None = None) -> RunnerController:
    """The grasp runner's controller around an observation-vector controller."""
    from policy.learned import LearnedController

    return LearnedController(VectorPolicy(controller, name), params)  # type: ignore[arg-type]


def run_device_episode(device: GloveDevice, controller: RunnerController, task: GraspTask,
                       duration_s: float, params: GloveParams | None = None
                       ) -> dict[str, float]:
    """One episode on `device` through the grasp runner (its safety limits, its pacing), as
    the app runs a grasp on the glove; success, slip and return are the device's judgement,
    peak force and force smoothness come from the observations (as the environment's). A
    safety stop (a firmware stop-fault) counts as a failure, as the environment ends on one."""
    from policy.runner import GraspRunner, RunnerSample, TrialRequest
    from policy.safety import SafetyLimits

    if not isinstance(device, JudgesEpisodes):
        raise ValueError(f"a {device.info.kind} device does not judge its grasps: evaluate "
                         "on the simulation or the physics emulator")
    params = params or default_params()
    samples: list[RunnerSample] = []

    def keep(item: object) -> None:
        if isinstance(item, RunnerSample):
            samples.append(item)

    runner = GraspRunner(device, controller, SafetyLimits.for_device(params), listeners=[keep])
    try:
        runner.request_trial(TrialRequest(task, duration_s=duration_s))
        deadline = time.monotonic() + duration_s + 60.0
        while runner.last_result is None:
            if time.monotonic() > deadline:
                raise RuntimeError(f"the {task.object_name} episode on the "
                                   f"{device.info.kind} did not end")
            time.sleep(0.05)
        result = runner.last_result
    finally:
        runner.close()
    ret = device.episode_return()
    success, slip = result.success, result.slip_m
    if result.status == "safety_stopped":
        # As the environment ends an episode on a stop-fault: a failure, judged up to there.
        judged = device.grasp_outcome()
        success = False
        slip = slip if slip is not None else (judged.max_slip_m if judged else None)
    if success is None or slip is None or ret is None:
        raise RuntimeError(f"the {device.info.kind} did not judge the {task.object_name} "
                           f"episode ({result.status}: {result.stop_reason})")
    forces = np.array([s.observation.force[:ROTARY] for s in samples])
    period = device.control_period_s
    # The glove is open at reset: the first step's rate is from zero force.
    rates = np.abs(np.diff(forces, axis=0, prepend=0.0)) / period
    return {"success": float(success), "peak": result.peak_force,
            "slip": slip, "rate": float(np.mean(rates)) if len(rates) else 0.0,
            "return": ret}


def evaluate_on_device(device: GloveDevice, controller: RunnerController, episodes: int = 10,
                       seed: int = 0, objects: Sequence[str] | None = None,
                       name: str = "controller", cfg: GraspEnvCfg | None = None
                       ) -> EvaluationResult:
    """`evaluate`'s episodes (same seeds, same result) on a device that judges its grasps;
    each episode lasts the environment's `episode_s`."""
    objects = _objects(episodes, objects)
    duration = (cfg or GraspEnvCfg()).episode_s
    results = []
    for obj in objects:
        grasp = object_spec(obj).grasp
        eps = [run_device_episode(device, controller,
                                  GraspTask(grasp, obj, seed=episode_seed(seed, obj, i)),
                                  duration)
               for i in range(episodes)]
        results.append(_object_result(obj, eps))
    # A device runs its own actuators: the firmware, on the emulator and on the glove.
    actuators = getattr(getattr(device, "cfg", None), "actuators", "firmware")
    return EvaluationResult(name, seed, episodes, tuple(results), actuators)


def evaluate_on_emulator(controller: Controller, episodes: int = 10, seed: int = 0,
                         objects: Sequence[str] | None = None, cfg: GraspEnvCfg | None = None,
                         name: str = "controller") -> EvaluationResult:
    """`evaluate` on the physics emulator: the firmware behind a pty, the simulated hand and
    each episode's object as its plant, at real time (about 8 s an episode: the grasp, then
    the safe-speed release before the next). The emulator runs the environment's default
    configuration (firmware actuators): cfg must be None or that."""
    from firmware.emulator_device import EmulatorDevice
    from firmware.emulator_process import EmulatorConfig, EmulatorProcess
    from glove.serial_config import SerialConfig

    if cfg is not None and cfg != GraspEnvCfg():
        raise ValueError("the physics emulator runs the environment's default configuration "
                         "(firmware actuators, the default randomization and success rule)")
    objects = _objects(episodes, objects)
    glove_seed = GraspEnvCfg().sim.glove_seed   # the glove unit the simulation has
    emu = EmulatorProcess(EmulatorConfig(seed=glove_seed, object=objects[0]))
    try:
        port = emu.start()
        device = EmulatorDevice(SerialConfig(port), plant=emu)
        try:
            return evaluate_on_device(device, runner_controller(controller, name), episodes,
                                      seed, objects, name)
        finally:
            device.close()
    finally:
        emu.stop()


def format_table(result: EvaluationResult) -> str:
    rows = [f"{'object':<13} {'grasp':<9} {'success':>8} {'peak F (N)':>10} "
            f"{'slip (mm)':>9} {'|dF/dt| (N/s)':>13}"]
    for o in result.objects:
        rows.append(f"{o.object:<13} {o.grasp:<9} {o.success_rate:>8.0%} "
                    f"{o.mean_peak_force_n:>10.2f} {o.mean_slip_m * 1e3:>9.1f} "
                    f"{o.mean_force_rate_n_s:>13.2f}")
    rows.append(f"{'mean':<23} {result.mean_success:>8.0%}")
    return "\n".join(rows)
