"""A patient's lowered force limits shape the controller's output: a preview on the simulated
glove (firmware actuators) never safety-stops on a command the policy or the baseline chose."""

from __future__ import annotations

import numpy as np
import pytest

from glove.device import ROTARY, GraspTask, Mode
from glove.limits import limits_of
from policy.evaluate import runner_controller
from policy.learned import action_to_command, load_controller
from policy.runner import Collector, GraspRunner, RunnerCfg, RunnerSample, TrialRequest
from policy.safety import SafetyLimits
from policy.scripted import ScriptedController
from sim.device import SimDevice

# Power and precision grasps: the jar (all six actuators force-controlled) and the pen.
TASKS = (GraspTask("cylinder", "glue_jar", seed=3), GraspTask("tripod", "pen", seed=4))


def _forty_percent(params) -> SafetyLimits:
    dev = limits_of(params).force_max
    return SafetyLimits.for_device(params, tuple(0.4 * f for f in dev))


def _preview(controller, limits: SafetyLimits, task: GraspTask) -> tuple[str, str, list]:
    dev = SimDevice()
    col = Collector()
    runner = GraspRunner(dev, controller, limits, RunnerCfg(realtime=False), [col])
    try:
        runner.request_trial(TrialRequest(task, duration_s=2.0))
        assert runner.wait_idle(120.0)
        result = runner.last_result
    finally:
        runner.close()
        dev.close()
    assert result is not None
    return result.status, result.stop_reason, col.of(RunnerSample)


@pytest.mark.parametrize("which", ["shipped", "scripted"])
def test_forty_percent_patient_preview_has_no_bad_command_stop(params, which):
    limits = _forty_percent(params)
    for task in TASKS:
        controller = (load_controller(params=params) if which == "shipped"
                      else runner_controller(ScriptedController(params=params), "scripted",
                                             params))
        status, reason, samples = _preview(controller, limits, task)
        assert "bad_command" not in reason, f"{which} on {task.object_name}: {reason}"
        assert samples, f"{which} on {task.object_name}: {status} {reason}"
        for s in samples:
            for i, sp in enumerate(s.command.setpoints):
                if sp.mode == Mode.FORCE:
                    assert 0.0 <= sp.value <= limits.force_max[i] + 1e-9


def test_scripted_baseline_squeezes_at_the_patient_maximum(params):
    """Clamped, not scaled: at full closing force it commands the patient's limit."""
    limits = _forty_percent(params)
    ctrl = runner_controller(ScriptedController(params=params), "scripted", params)
    _, _, samples = _preview(ctrl, limits, TASKS[0])
    first = samples[0].command.setpoints
    assert first[0].value == pytest.approx(limits.force_max[0])
    assert max(sp.value for sp in first[1:ROTARY]) == pytest.approx(limits.force_max[1])


def test_action_maps_into_the_limits_it_is_given(params):
    dev = limits_of(params).force_max
    half = tuple(0.5 * f for f in dev)
    full = action_to_command(np.ones(6), "cylinder", params, half)
    assert [sp.value for sp in full.setpoints] == pytest.approx(list(half))
    none = action_to_command(-np.ones(6), "cylinder", params, half)
    assert all(sp.value == 0.0 for sp in none.setpoints)
    with pytest.raises(ValueError, match="thumb must be in"):
        action_to_command(np.ones(6), "cylinder", params, (99.0,) + half[1:])


def test_forty_percent_patient_jar_grasp_is_not_stopped_for_over_force(params):
    """The current loop once overshot a contact (5.2 N commanded, up to 8.7 N on the nut), so
    the runner's over-force check (limit x 1.25) stopped the grasp; FORCE's current cap bounds
    the overshoot."""
    ctrl = runner_controller(ScriptedController(params=params), "scripted", params)
    status, reason, _ = _preview(ctrl, _forty_percent(params), TASKS[0])
    assert status == "completed", reason
