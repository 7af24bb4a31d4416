"""The grasp success rule, in one place: the environment's `info["is_success"]`, and
`SimDevice.grasp_outcome` (so the app's preview result) both follow it. The environment
alone also ends an episode early (paper Sec. 4.2.3: finger spread over 4 mm, slip over
3 cm, a firmware fault; `sim.env`), which is no part of this rule: on the robust suite a
review found 2 of the bench's 90 baseline episodes ended that way in the environment
(spread 4.4 and 4.05 mm) that the simulated glove, judged by this rule alone, counts held.

A control step *holds* when the lift has started, the object is raised at least
`GraspEnvCfg.success_raise_m` (2 cm) and its slip (Eq. 21, `GraspScene.vertical_slip_m`) is
under `success_slip_m` (1 cm). A grasp succeeds when its last `success_hold_s` (1 s) of
control steps all held.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from glove.device import GraspOutcome

if TYPE_CHECKING:
    from sim.env import GraspEnvCfg
    from sim.scene import GraspScene


def holds(scene: GraspScene, cfg: GraspEnvCfg) -> bool:
    """Whether this control step holds the object (lifted, raised enough, slip small)."""
    return bool(scene.lifted and scene.object_raise_m() >= cfg.success_raise_m
                and scene.vertical_slip_m() < cfg.success_slip_m)


def hold_steps(cfg: GraspEnvCfg, control_period_s: float) -> int:
    """How many consecutive holding steps make a success (1 s at 10 Hz: 10)."""
    if not control_period_s > 0:
        raise ValueError(f"control_period_s must be > 0, got {control_period_s}")
    return int(round(cfg.success_hold_s / control_period_s))


@dataclass
class OutcomeTracker:
    """Follows one grasp step by step: the run of holding steps and the largest slip.
    Once the physics blew up (`GraspScene.plant_ok`) the grasp is void: it fails, and its
    slip is the largest before the blow-up."""

    cfg: GraspEnvCfg
    control_period_s: float
    held_steps: int = 0
    max_slip_m: float = 0.0
    steps: int = 0
    void: bool = False

    def reset(self) -> None:
        self.held_steps, self.max_slip_m, self.steps, self.void = 0, 0.0, 0, False

    def update(self, scene: GraspScene) -> bool:
        """Account one control step (call after the scene stepped); returns whether it held."""
        self.steps += 1
        self.void = self.void or not scene.plant_ok
        if self.void:
            self.held_steps = 0
            return False
        held = holds(scene, self.cfg)
        self.held_steps = self.held_steps + 1 if held else 0
        self.max_slip_m = max(self.max_slip_m, scene.vertical_slip_m())
        return held

    @property
    def succeeded(self) -> bool:
        """The last `success_hold_s` of steps all held (never once the physics blew up)."""
        return not self.void and self.held_steps >= hold_steps(self.cfg, self.control_period_s)

    def outcome(self) -> GraspOutcome:
        return GraspOutcome(self.succeeded, self.max_slip_m)
