"""The hand-rest what-if: the patient's four fingers' springs pull toward a flexed rest, the
thumb's and the default patient's toward 0 rad."""

from __future__ import annotations

import math
from dataclasses import replace

import mujoco
import numpy as np
import pytest

from bench.bench_hand_rest import OUTCOMES, flexed_patient, probe_at_max, table
from glove.params import FINGERS
from policy.holding import probe_env
from sim.env import GraspEnvCfg
from sim.model import PatientProfile
from sim.suite import suite_named


def _spring_torque_at_open_hand(env, joint: str) -> float:
    """The joint's passive spring torque (N·m) with every joint at 0 rad."""
    env.reset(seed=5_000_000, options={"object": "glue_jar"})
    sc = env.scene
    m, d = sc.model, mujoco.MjData(sc.model)
    mujoco.mj_forward(m, d)
    return float(d.qfrc_spring[m.jnt_dofadr[m.joint(joint).id]])


def test_the_fingers_springs_pull_toward_the_flexed_rest_and_the_thumbs_do_not():
    flexed_hand = flexed_patient(math.radians(51), math.radians(30))
    cfg = GraspEnvCfg(suite=suite_named("nominal"))
    model, flexed = probe_env(cfg), probe_env(replace(cfg, patient=flexed_hand))
    for d in FINGERS:
        for joint, angle in (("mcp", flexed_hand.finger_mcp_rest_rad),
                             ("pip", flexed_hand.finger_ip_rest_rad),
                             ("dip", flexed_hand.finger_ip_rest_rad)):
            name = f"{d}_{joint}"
            torque = _spring_torque_at_open_hand(flexed, name)
            k = flexed.scene.model.jnt_stiffness[flexed.scene.model.joint(name).id]
            assert k > 0 and torque == pytest.approx(k * angle, rel=1e-9), name
            assert _spring_torque_at_open_hand(model, name) == 0.0, name
    for name in ("thumb_mcp", "thumb_ip"):
        assert _spring_torque_at_open_hand(flexed, name) == 0.0, name
    model.close()
    flexed.close()


def test_rest_angles_outside_the_joints_range_are_refused():
    with pytest.raises(ValueError, match="finger_mcp_rest_rad"):
        flexed_patient(-0.1, 0.5)
    with pytest.raises(ValueError, match="finger_ip_rest_rad"):
        flexed_patient(0.5, float("nan"))
    with pytest.raises(ValueError, match=r"finger_mcp_rest_rad must be at most 1.571 rad"):
        PatientProfile(finger_mcp_rest_rad=1.6).validate()


def test_a_probe_ends_in_one_of_the_outcomes_and_the_table_counts_every_episode():
    env = probe_env(GraspEnvCfg(suite=suite_named("robust")))
    results = {"model": [probe_at_max(env, 5_000_000 + i, "paper_bowl") for i in range(2)]}
    env.close()
    for outcome, mcp in results["model"]:
        assert outcome in OUTCOMES and np.isfinite(mcp) and mcp > 0
    text = table(results)
    assert "held" in text.splitlines()[-1] and "of 2" in text.splitlines()[-1]
