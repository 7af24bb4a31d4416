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
from policy.holding import MinHold, closing_digits, hold_stats, min_holding_force, probe_env
from policy.safety import AcceptsForceLimits
from sim.env import GraspEnv, GraspEnvCfg
from sim.objects import OBJECT_NAMES, object_spec
from sim.outcome import hold_steps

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
    mean_hold_force_n: float | None = None
    """Mean measured force of the closing digits over the last second (the hold), over the
    successful episodes (`policy.holding.hold_stats`); None if none succeeded."""
    mean_ripple: float | None = None
    """Hold-phase ripple (each closing digit's std over mean in the last second, averaged),
    over the successful episodes; None if none succeeded."""
    min_hold_force_n: float | None = None
    """Mean minimum holding force (N, `policy.holding`) over the episodes within the
    patient's limits where the device maximum held; None if not measured or none."""
    beyond_limits: int = 0
    """Episodes whose minimum holding force lies beyond the patient's limits: reported
    apart from the others."""
    within_success_rate: float | None = None
    """Success rate over the episodes whose minimum holding force lies within the patient's
    limits (None: min force not measured, or no such episode)."""
    beyond_success_rate: float | None = None
    """Success rate over the episodes beyond them (None: none)."""
    unheld: int = 0
    """Episodes that no constant force up to the device maximum holds (apart too)."""
    unheld_success_rate: float | None = None
    """Success rate over those (None: none)."""
    successes: tuple[bool, ...] = ()
    """Each episode's strict success, in seed order (to compare controllers per episode)."""
    hold_forces_n: tuple[float | None, ...] = ()
    """Each episode's hold force (N; None: it did not succeed), in seed order."""
    plant_faults: int = 0
    """Episodes whose physics blew up (`sim.scene.GraspScene.plant_ok`): ended there and
    counted as failures; their peak force and slip are those from before the blow-up."""


@dataclass(frozen=True)
class EvaluationResult:
    controller: str
    seed: int
    episodes_per_object: int
    objects: tuple[ObjectResult, ...]
    actuators: str
    """The sim's actuator model (sim.model.ACTUATOR_MODELS) the episodes ran with."""
    suite: str = "nominal"
    """The evaluation suite (`sim.suite`) the episodes were drawn from."""

    @property
    def mean_success(self) -> float:
        return float(np.mean([o.success_rate for o in self.objects]))

    def to_dict(self) -> dict[str, Any]:
        return {"controller": self.controller, "actuators": self.actuators, "seed": self.seed,
                "suite": self.suite, "episodes_per_object": self.episodes_per_object,
                "mean_success_rate": self.mean_success,
                "objects": {o.object: asdict(o) for o in self.objects}}


def run_episode(env: GraspEnv, controller: Controller, seed: int, obj: str
                ) -> dict[str, Any]:
    """One episode of `controller`: success, peak force, slip, force smoothness, return,
    and (a successful episode) the hold phase's mean force and ripple; "limits": the
    episode's patient force limits."""
    if hasattr(controller, "reset"):
        controller.reset()
    obs, info = env.reset(seed=seed, options={"object": obj})
    if isinstance(controller, AcceptsForceLimits):
        controller.set_force_limits(env.force_limits)   # the episode's patient limits
    peak, slip, rates, ret, success = 0.0, 0.0, [], 0.0, False
    forces = []
    while True:
        obs, r, term, trunc, info = env.step(np.asarray(controller(obs), dtype=np.float32))
        ret += r
        forces.append(info["force"])
        if not info["plant_fault"]:      # a blown-up world's readings are no grasp's
            peak = max(peak, float(np.max(info["force"][:ROTARY])))
            slip = max(slip, float(info["slip_m"]))
        rates.append(float(np.mean(np.abs(info["force_rate_n_s"]))))
        if term or trunc:
            success = bool(info["is_success"])
            break
    out: dict[str, Any] = {"success": float(success), "peak": peak, "slip": slip,
                           "rate": float(np.mean(rates)), "return": ret,
                           "limits": env.force_limits,
                           "plant_fault": bool(info["plant_fault"])}
    if success:
        n = hold_steps(env.cfg, env.control_period_s)
        out["hold"], out["ripple"] = hold_stats(np.array(forces), closing_digits(env.grasp), n)
    return out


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


def _mean_or_none(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None


def _object_result(obj: str, eps: list[dict[str, Any]],
                   mins: list[MinHold] | None = None) -> ObjectResult:
    ok = [bool(e["success"]) for e in eps]
    held = [e for e in eps if e["success"]]
    within_ok: list[bool] = []
    beyond_ok: list[bool] = []
    unheld_ok: list[bool] = []
    min_n: list[float] = []
    for e, m in zip(eps, mins or [], strict=False):
        ok_e = bool(e["success"])
        if m.force_n is None:
            unheld_ok.append(ok_e)
        elif m.beyond_limits:
            beyond_ok.append(ok_e)
        else:
            within_ok.append(ok_e)
            min_n.append(m.force_n)
    return ObjectResult(
        object=obj, grasp=object_spec(obj).grasp, episodes=len(eps),
        success_rate=float(np.mean(ok)),
        mean_peak_force_n=float(np.mean([e["peak"] for e in eps])),
        mean_slip_m=float(np.mean([e["slip"] for e in eps])),
        mean_force_rate_n_s=float(np.mean([e["rate"] for e in eps])),
        mean_return=float(np.mean([e["return"] for e in eps])),
        mean_hold_force_n=_mean_or_none([e["hold"] for e in held if "hold" in e]),
        mean_ripple=_mean_or_none([e["ripple"] for e in held if "ripple" in e]),
        min_hold_force_n=_mean_or_none(min_n),
        beyond_limits=len(beyond_ok),
        within_success_rate=_mean_or_none([float(x) for x in within_ok]),
        beyond_success_rate=_mean_or_none([float(x) for x in beyond_ok]),
        unheld=len(unheld_ok),
        unheld_success_rate=_mean_or_none([float(x) for x in unheld_ok]),
        successes=tuple(ok),
        hold_forces_n=tuple(e.get("hold") if e["success"] else None for e in eps),
        plant_faults=sum(bool(e.get("plant_fault")) for e in eps))


def minimum_holding_forces(episodes: int, seed: int = 0, objects: Sequence[str] | None = None,
                           cfg: GraspEnvCfg | None = None) -> dict[str, list[MinHold]]:
    """Each episode's minimum holding force (`policy.holding`), per object, on `evaluate`'s
    seeds: controller-independent, so one call serves every controller evaluated on them."""
    objects = _objects(episodes, objects)
    env, probes = GraspEnv(cfg), probe_env(cfg)
    out: dict[str, list[MinHold]] = {}
    for obj in objects:
        out[obj] = []
        for i in range(episodes):
            s = episode_seed(seed, obj, i)
            env.reset(seed=s, options={"object": obj})   # this episode's patient limits
            out[obj].append(min_holding_force(probes, s, obj, env.force_limits))
    env.close()
    probes.close()
    return out


def evaluate(controller: Controller, episodes: int = 10, seed: int = 0,
             objects: Sequence[str] | None = None, cfg: GraspEnvCfg | None = None,
             name: str = "controller",
             min_hold: dict[str, list[MinHold]] | None = None) -> EvaluationResult:
    """Per-object success rate, peak force, slip, force smoothness, hold force and ripple
    over `episodes`; with `min_hold` (`minimum_holding_forces` of the same episodes) also
    the minimum holding force and the episodes beyond the patient's limits, apart."""
    objects = _objects(episodes, objects)
    env = GraspEnv(cfg)
    results = []
    for obj in objects:
        eps = [run_episode(env, controller, episode_seed(seed, obj, i), obj)
               for i in range(episodes)]
        mins = None if min_hold is None else min_hold[obj]
        if mins is not None and len(mins) != episodes:
            raise ValueError(f"min_hold for {obj} has {len(mins)} episodes, expected "
                             f"{episodes}")
        results.append(_object_result(obj, eps, mins))
    env.close()
    return EvaluationResult(name, seed, episodes, tuple(results), env.cfg.sim.actuators,
                            env.cfg.suite.name)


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
                       ) -> dict[str, Any]:
    """One episode on `device` through the grasp runner (its safety limits, its pacing), as
    the app runs a grasp on the glove; success, slip and return are the device's judgement,
    peak force and force smoothness come from the observations (as the environment's). A
    safety stop (a firmware stop-fault) counts as a failure, as the environment ends on one;
    so does a blow-up of the device's simulated physics (`plant_fault`: void, its blown-up
    step no sample)."""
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
    out: dict[str, Any] = {"success": float(success), "peak": result.peak_force,
                           "slip": slip, "rate": float(np.mean(rates)) if len(rates) else 0.0,
                           "return": ret,
                           "plant_fault": result.void}
    n = hold_steps(GraspEnvCfg(), period)
    if success and len(forces) >= n:
        out["hold"], out["ripple"] = hold_stats(forces, closing_digits(task.grasp), n)
    return out


def evaluate_on_device(device: GloveDevice, controller: RunnerController, episodes: int = 10,
                       seed: int = 0, objects: Sequence[str] | None = None,
                       name: str = "controller", cfg: GraspEnvCfg | None = None
                       ) -> EvaluationResult:
    """`evaluate`'s episodes (same seeds) on a device that judges its grasps; each episode
    lasts the environment's `episode_s`. The device judges by the success rule alone
    (`sim.outcome`), without the environment's early ends (finger spread, slip), so a
    result can differ where an episode of `evaluate` ended early."""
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


def _opt(v: float | None, fmt: str, scale: float = 1.0) -> str:
    return "-" if v is None else format(v * scale, fmt)


def format_table(result: EvaluationResult) -> str:
    """One row per object: success (all episodes; within / beyond the patient's limits
    where the minimum holding force was measured), peak force, slip, smoothness, the hold's
    mean force and ripple, the minimum holding force."""
    rows = [f"suite {result.suite}, {result.episodes_per_object} episodes per object, "
            f"{result.actuators} actuators, seed {result.seed}",
            f"{'object':<13} {'grasp':<9} {'success':>8} {'peak F (N)':>10} "
            f"{'slip (mm)':>9} {'|dF/dt| (N/s)':>13} {'hold F (N)':>10} {'ripple':>7} "
            f"{'min F (N)':>9} {'within':>7} {'beyond':>10} {'unheld':>10}"]
    for o in result.objects:
        beyond = "-" if o.beyond_success_rate is None else (
            f"{o.beyond_limits} ({o.beyond_success_rate:.0%})")
        unheld = "-" if o.unheld_success_rate is None else (
            f"{o.unheld} ({o.unheld_success_rate:.0%})")
        rows.append(f"{o.object:<13} {o.grasp:<9} {o.success_rate:>8.0%} "
                    f"{o.mean_peak_force_n:>10.2f} {o.mean_slip_m * 1e3:>9.1f} "
                    f"{o.mean_force_rate_n_s:>13.2f} {_opt(o.mean_hold_force_n, '.2f'):>10} "
                    f"{_opt(o.mean_ripple, '.1%'):>7} {_opt(o.min_hold_force_n, '.2f'):>9} "
                    f"{_opt(o.within_success_rate, '.0%'):>7} {beyond:>10} {unheld:>10}")
    rows.append(f"{'mean':<23} {result.mean_success:>8.0%}")
    if blown := sum(o.plant_faults for o in result.objects):
        rows.append(f"{blown} episode(s) ended as the physics blew up: counted as failures, "
                    "their readings left out")
    if any(o.within_success_rate is not None or o.beyond_limits or o.unheld
           for o in result.objects):
        rows.append("min F: mean minimum holding force (constant, the same on each closing "
                    "digit) of the episodes within the patient's limits; within: success "
                    "over those; beyond: episodes beyond this patient's limits (their "
                    "success); unheld: episodes no constant force up to the device maximum "
                    "holds (their success); both reported apart")
    return "\n".join(rows)
