"""The device limits table: its numbers come from glove_params.toml and protocol.json, and a
custom parameter file flows through to everything that reads a maximum."""

from __future__ import annotations

from dataclasses import replace
from importlib import resources

import numpy as np
import pytest

from glove import protocol
from glove.device import ACTUATORS, LINEAR, ROTARY, Command, Mode
from glove.kinematics import stroke_range
from glove.limits import FORCE_UNITS, TRIAL_S, default_limits, limits_of
from glove.params import DIGITS, default_params, load_params
from policy.learned import action_to_command
from policy.safety import SafetyLimits, check_command
from sessions.store import SessionStore
from sim.observation import ObsRanges

pytestmark = pytest.mark.numerics   # also run on another FP path: tests/fp_paths.py


@pytest.fixture(scope="module")
def weak_params():
    """A glove whose linear actuators give 9 N and whose thumb CMC gives 0.2 N·m."""
    p = default_params()
    return replace(p, actuators=replace(p.actuators, linear_force_max_n=9.0,
                                        rotary_torque_max_nm=0.2))


def test_default_limits_are_the_papers_and_the_specs():
    p, lim = default_params(), default_limits()
    assert lim.force_max == (13.0,) * len(LINEAR) + (0.35,)
    assert lim.position_max[:ROTARY] == tuple(
        stroke_range(p.digit(d), p.joint_limits).max_mm * 1e-3 for d in DIGITS)
    assert (lim.position_min[ROTARY], lim.position_max[ROTARY]) == p.thumb_cmc.c1_range_rad
    assert lim.control_hz == 100.0 and lim.telemetry_hz == 10.0
    assert lim.control_period_s == pytest.approx(0.1)
    assert lim.cal_table_actuator_first == 0 and lim.cal_table_fsr_first == 6
    assert lim.cal_table_fsr_first == protocol.SPEC.cal_target_fsr_first
    assert lim.heartbeat_timeout_s == pytest.approx(0.3)
    assert lim.speed_max[0] == pytest.approx(0.020) and lim.release_speed[0] == pytest.approx(0.005)
    assert FORCE_UNITS[ROTARY] == "N·m" and len(FORCE_UNITS) == len(ACTUATORS)
    assert TRIAL_S == 4.0
    assert limits_of(p) is lim        # cached per parameter object


def test_custom_params_flow_to_every_maximum(weak_params):
    lim = limits_of(weak_params)
    assert lim.force_max == (9.0,) * 5 + (0.2,)
    # Policy action scale: a full action asks for the custom maximum.
    cmd = action_to_command(np.ones(len(ACTUATORS)), "cylinder", weak_params)
    assert [sp.value for sp in cmd.setpoints] == list(lim.force_max)
    # Runner safety limits refuse 10 N on this glove.
    safety = SafetyLimits.for_device(weak_params)
    assert check_command(Command.all(Mode.FORCE, 10.0), safety) is not None
    # Observation ranges span the custom force range.
    r = ObsRanges.of(weak_params)
    assert r.span[len(ACTUATORS):2 * len(ACTUATORS)].tolist() == list(lim.force_max)


def test_store_bounds_patient_limits_by_the_gloves_limits(tmp_path, weak_params):
    with SessionStore(tmp_path / "s.db", limits=limits_of(weak_params)) as store:
        p = store.create_patient("P-0001", "right")
        assert p.force_limits == limits_of(weak_params).force_max
        with pytest.raises(ValueError, match="index"):
            store.create_patient("P-0002", "right", force_limits={"index": 10.0})
    with SessionStore(tmp_path / "s.db") as store:   # the packaged glove allows 13 N
        assert store.create_patient("P-0003", "right", force_limits={"index": 10.0})


def test_a_params_file_changes_the_limits(tmp_path):
    text = (resources.files("glove") / "data" / "glove_params.toml").read_text("utf-8")
    assert "linear_force_max_n = 13.0" in text
    path = tmp_path / "glove.toml"
    path.write_text(text.replace("linear_force_max_n = 13.0", "linear_force_max_n = 11.0"))
    assert limits_of(load_params(path)).force_max[:ROTARY] == (11.0,) * 5
