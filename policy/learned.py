"""A trained policy as a controller: for the evaluator and for the grasp runner.

`LearnedPolicy` maps the environment's observation vector to its action (what
`policy.evaluate` and training use). `LearnedController` is the runner's `Controller`: it
normalizes a device `Observation` with `sim.observation` (the same function the environment
uses) and turns the action into a `Command` exactly as the environment applies it, so the
simulated glove and the real one see the same policy. The action maps into the patient's
force limits (the runner gives them, `set_force_limits`), as the environment maps it into
its episode's.

Inference runs on one torch thread without autograd: about 0.1 ms per control step.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import torch

from glove.device import ACTUATORS, ActuatorSetpoint, Command, GraspTask, Mode, Observation
from glove.grasps import grasp_type
from glove.limits import limits_of
from glove.params import GloveParams, default_params
from policy.checkpoint import LoadedPolicy, load_grasp_policy
from policy.safety import AcceptsForceLimits, checked_force_limits
from policy.train import DEFAULT_POLICY_PATH


class LearnedPolicy:
    """`__call__(obs_vector) -> action` for a loaded actor (deterministic, no noise)."""

    def __init__(self, loaded: LoadedPolicy, threads: int | None = 1) -> None:
        self.loaded = loaded
        self.actor = loaded.actor.eval()
        self.name = loaded.meta.algorithm
        self.version = loaded.meta.version
        if threads is not None:
            torch.set_num_threads(threads)

    @staticmethod
    def from_path(path: str | Path | None = None, glove_version: str | None = None
                  ) -> LearnedPolicy:
        """Load a grasp policy (the shipped one by default) for this build's observation
        and a glove parameter version (default: the packaged parameters'); refuses a policy
        trained for another."""
        return LearnedPolicy(load_grasp_policy(path or DEFAULT_POLICY_PATH, glove_version))

    def reset(self) -> None:
        """Stateless: nothing to reset (the evaluator calls this every episode)."""

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = torch.from_numpy(np.asarray(obs, dtype=np.float32))
        with torch.inference_mode():
            return self.actor(x).numpy()


def action_to_command(action: np.ndarray, grasp: str, params: GloveParams,
                      force_max: tuple[float, ...] | None = None) -> Command:
    """The command the grasp environment applies for `action` (Box(-1, 1), ACTUATORS
    order): FORCE actuators get (a + 1) / 2 of their force limit (the paper's sigmoid times
    the force factor, Sec. 4.2.2): `force_max`, the patient's limits (N, N·m), or the
    device's when None, so every action lies within them; digits the grasp type holds in
    position get POSITION at the grasp's hold fraction of their stroke (their action is
    ignored)."""
    a = np.asarray(action, dtype=np.float64).reshape(len(ACTUATORS))
    if not np.all(np.isfinite(a)):
        raise ValueError(f"action must be finite, got {a}")
    g = grasp_type(grasp)
    lim = limits_of(params)
    fmax = lim.force_max if force_max is None else checked_force_limits(force_max,
                                                                        lim.force_max)
    pmax = lim.position_max
    sps = []
    for i, mode in enumerate(g.control):
        if mode == Mode.FORCE:
            value = (float(np.clip(a[i], -1.0, 1.0)) + 1.0) * 0.5 * fmax[i]
            sps.append(ActuatorSetpoint(Mode.FORCE, min(max(value, 0.0), fmax[i])))
        else:
            sps.append(ActuatorSetpoint(Mode.POSITION, g.hold_fraction[i] * pmax[i]))
    return Command(tuple(sps))


class LearnedController:
    """The grasp runner's `Controller` around a learned policy."""

    def __init__(self, policy: LearnedPolicy, params: GloveParams | None = None) -> None:
        from sim.observation import normalize_observation

        self.policy = policy
        self.params = params or default_params()
        self.name = f"{policy.name}"
        self.version = policy.version
        self._normalize = normalize_observation
        self._grasp: str | None = None
        self._force_max: tuple[float, ...] | None = None

    def set_force_limits(self, force_max: tuple[float, ...]) -> None:
        """Map the policy's actions into these limits (the patient's, from the runner); a
        wrapped policy that shapes its own output to them is told too."""
        self._force_max = checked_force_limits(force_max, limits_of(self.params).force_max)
        if isinstance(self.policy, AcceptsForceLimits):
            self.policy.set_force_limits(self._force_max)

    def reset(self, task: GraspTask) -> None:
        grasp_type(task.grasp)  # refuses an unknown grasp type
        self._grasp = task.grasp
        self.policy.reset()

    def __call__(self, obs: Observation) -> Command:
        if self._grasp is None:
            raise RuntimeError("call reset(task) before the first observation")
        vec = self._normalize(obs, self.params, self._grasp)
        return action_to_command(self.policy(vec), self._grasp, self.params, self._force_max)


def load_controller(path: str | Path | None = None, params: GloveParams | None = None
                    ) -> LearnedController:
    """The shipped policy (or the one at `path`) as a runner Controller."""
    params = params or default_params()
    return LearnedController(LearnedPolicy.from_path(path, params.version), params)
