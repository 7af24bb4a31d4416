"""`exoglove evaluate`: success rate per object of a controller over randomized episodes.

On the simulation it also reports each object's hold-phase force and ripple and the minimum
holding force of the same episodes (`policy.holding`; `--no-min-force` skips that, it costs
about six episodes each); episodes whose minimum holding force lies beyond the episode's
patient limits are reported apart. `--suite robust` draws placement, friction, mass, the
patient's stiffness and force limits per episode (`sim.suite`)."""

from __future__ import annotations

import argparse
import json
from dataclasses import dataclass

CONTROLLERS = ("ddpg", "scripted")
GLOVES = ("sim", "emulator")


@dataclass(frozen=True)
class EvaluateConfig:
    controller: str = "ddpg"
    policy: str | None = None
    """Policy file for the ddpg controller (None: the shipped checkpoint)."""
    episodes: int = 10
    seed: int = 0
    objects: tuple[str, ...] = ()
    json: bool = False
    actuators: str = "firmware"
    """sim.model.ACTUATOR_MODELS: the firmware in the loop, or ideal motors (for comparison)."""
    glove: str = "sim"
    """Where the episodes run: "sim" (in process) or "emulator" (the physics emulator)."""
    suite: str = "nominal"
    """sim.suite.SUITES: what varies per episode."""
    min_force: bool = True
    """Measure each episode's minimum holding force (sim only; about six episodes each)."""


def register(subparsers: argparse._SubParsersAction) -> None:
    from sim.model import ACTUATOR_MODELS, SimCfg
    from sim.suite import SUITES
    p = subparsers.add_parser(
        "evaluate", help="success rate per object of a controller in simulation",
        description="Run N randomized episodes per Table 3 object and print the strict "
                    "lift-and-hold success rate, peak force, slip and force smoothness.")
    p.add_argument("--controller", choices=CONTROLLERS, default="ddpg",
                   help="controller to evaluate (default: ddpg, the learned policy)")
    p.add_argument("--policy", default=None, metavar="PATH",
                   help="policy checkpoint for --controller ddpg (default: the shipped "
                        "policy/checkpoints/ddpg_grasp.pt)")
    p.add_argument("--episodes", type=int, default=10, help="episodes per object")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--object", action="append", dest="objects", default=None,
                   help="evaluate only this object (repeatable)")
    p.add_argument("--json", action="store_true", help="print the result as JSON")
    p.add_argument("--actuators", choices=ACTUATOR_MODELS, default=SimCfg().actuators,
                   help="firmware: the firmware's control core drives the actuator model "
                        "(default); ideal: motors apply the commanded force exactly (sim only)")
    p.add_argument("--glove", choices=GLOVES, default="sim",
                   help="sim: in process (default); emulator: the firmware behind a pty with "
                        "the simulated hand as its plant, over the wire at real time")
    p.add_argument("--suite", choices=SUITES, default="nominal",
                   help="nominal: size and mass +-15 %% and sensor noise (default); robust: "
                        "also placement, friction, mass, the patient's finger stiffness and "
                        "force limits (sim.suite, README)")
    p.add_argument("--no-min-force", action="store_true",
                   help="skip the minimum holding force (a bisection of about six episodes "
                        "per episode)")
    p.set_defaults(func=_main)


def _main(args: argparse.Namespace) -> int:
    if args.policy is not None and args.controller != "ddpg":
        raise ValueError("--policy applies to --controller ddpg only")
    cfg = EvaluateConfig(controller=args.controller, policy=args.policy,
                         episodes=args.episodes, seed=args.seed,
                         objects=tuple(args.objects or ()), json=args.json,
                         actuators=args.actuators, glove=args.glove, suite=args.suite,
                         min_force=not args.no_min_force)
    print(run_evaluate(cfg))
    return 0


def make_controller(name: str, policy: str | None = None):  # noqa: ANN201 - any callable
    if name == "ddpg":
        from policy.learned import LearnedPolicy
        return LearnedPolicy.from_path(policy)
    if name == "scripted":
        from policy.scripted import ScriptedController
        return ScriptedController()
    raise ValueError(f"unknown controller {name!r}; expected one of {', '.join(CONTROLLERS)}")


def run_evaluate(cfg: EvaluateConfig) -> str:
    """The evaluation's printed output (a table, or JSON with cfg.json)."""
    from policy.evaluate import (
        evaluate,
        evaluate_on_emulator,
        format_table,
        minimum_holding_forces,
    )
    if cfg.episodes < 1:
        raise ValueError(f"--episodes must be >= 1, got {cfg.episodes}")
    if cfg.glove == "emulator" and cfg.actuators != "firmware":
        raise ValueError(f"--actuators {cfg.actuators} applies to --glove sim only: the "
                         "emulator always runs the firmware")
    if cfg.glove == "emulator" and cfg.suite != "nominal":
        raise ValueError(f"--suite {cfg.suite} applies to --glove sim only: the emulator "
                         "runs the nominal suite")
    from sim.objects import object_spec
    for name in cfg.objects:
        object_spec(name)  # an unknown object is refused before a policy is loaded
    from sim.env import GraspEnvCfg
    from sim.model import SimCfg
    from sim.suite import suite_named
    env_cfg = GraspEnvCfg(sim=SimCfg(actuators=cfg.actuators), suite=suite_named(cfg.suite))
    env_cfg.validate()  # an unknown actuator model is refused before a policy is loaded
    controller = make_controller(cfg.controller, cfg.policy)
    objects = cfg.objects or None
    if cfg.glove == "emulator":
        result = evaluate_on_emulator(controller, episodes=cfg.episodes, seed=cfg.seed,
                                      objects=objects, cfg=env_cfg, name=cfg.controller)
    else:
        mins = (minimum_holding_forces(cfg.episodes, cfg.seed, objects, env_cfg)
                if cfg.min_force else None)
        result = evaluate(controller, episodes=cfg.episodes, seed=cfg.seed, objects=objects,
                          cfg=env_cfg, name=cfg.controller, min_hold=mins)
    return json.dumps(result.to_dict(), indent=2) if cfg.json else format_table(result)
