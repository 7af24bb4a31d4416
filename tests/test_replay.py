"""A trial's commands sent again to the simulated glove (`sim.replay`): on the hand that ran
them the replay retraces the trial exactly; on a hand ten times stiffer the fingers close
millimetres less; bad input is refused by name."""

from __future__ import annotations

import time

import numpy as np
import pytest

from glove.device import N_ACTUATORS, Command, GraspTask, Mode
from glove.params import default_params
from policy.evaluate import runner_controller
from policy.runner import GraspRunner, RunnerCfg, RunnerSample, TrialRequest
from policy.safety import SafetyLimits
from policy.scripted import ScriptedController
from sim.device import SimDevice
from sim.hand_profile import hand_options
from sim.model import PatientProfile
from sim.replay import Divergence, divergence, replay_commands

TASK = GraspTask("cylinder", "glue_jar", seed=5)
STIFF = PatientProfile(0.3, 0.2, 0.1, 0.002)      # ten times the default hand


@pytest.fixture(scope="module")
def trial() -> list[RunnerSample]:
    """A scripted grasp on the simulated glove's default hand, as the runner records it."""
    samples: list[RunnerSample] = []
    runner = GraspRunner(SimDevice(), runner_controller(ScriptedController(), "scripted"),
                         SafetyLimits.for_device(default_params()), RunnerCfg(realtime=False),
                         listeners=[lambda x: samples.append(x)
                                    if isinstance(x, RunnerSample) else None])
    try:
        runner.request_trial(TrialRequest(TASK, duration_s=6.0))
        deadline = time.monotonic() + 120
        while runner.last_result is None and time.monotonic() < deadline:
            time.sleep(0.02)
        assert runner.last_result is not None and runner.last_result.status == "completed"
    finally:
        runner.close()
    return samples


def _measured(samples: list[RunnerSample]) -> tuple[np.ndarray, np.ndarray]:
    return (np.array([s.observation.position for s in samples]),
            np.array([s.observation.force for s in samples]))


def test_the_same_commands_on_the_same_hand_retrace_the_trial(trial) -> None:
    replay = replay_commands(TASK, [s.command for s in trial])
    d = divergence(*_measured(trial), replay)
    assert d.n_samples == len(trial)
    assert max(d.position_rms) < 1e-9 and max(d.force_rms) < 1e-9


def test_on_a_stiffer_hand_the_fingers_close_less(trial) -> None:
    position, force = _measured(trial)
    stiff = GraspTask(TASK.grasp, TASK.object_name, seed=TASK.seed,
                      options=hand_options(STIFF))
    replay = replay_commands(stiff, [s.command for s in trial])
    assert replay.hand == STIFF
    d = divergence(position, force, replay)
    assert max(d.position_rms[:5]) > 2e-3            # millimetres, not noise
    # The stiffer hand resists: its fingers end short of where the glove's closed.
    assert (replay.position[-1, 1:5] < position[-1, 1:5]).all()


def test_bad_input_is_refused_by_name(trial) -> None:
    with pytest.raises(ValueError, match="at least one command"):
        replay_commands(TASK, [])
    with pytest.raises(ValueError, match=r"commands\[1\] must be a Command"):
        replay_commands(TASK, [Command.all(Mode.OFF), None])  # type: ignore[list-item]
    replay = replay_commands(TASK, [s.command for s in trial[:3]])
    position, force = _measured(trial[:3])
    with pytest.raises(ValueError, match="shape"):
        divergence(position[:, :5], force, replay)
    position[1, 2] = np.nan
    with pytest.raises(ValueError, match="finite"):
        divergence(position, force, replay)
    with pytest.raises(ValueError, match="position_rms must be finite"):
        Divergence(3, (0.0,) * (N_ACTUATORS - 1) + (-1.0,), (0.0,) * N_ACTUATORS)
