"""The simulated FSRs read the force of the grasp's contact on their digit's pad."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from glove.device import FINGERTIP_SENSORS
from policy.scripted import ScriptedController
from sim.env import GraspEnv

CLOSING_STEPS = 20          # 2 s: the baseline has closed and is lifting


class BlindPad(AssertionError):
    """The digit presses the object, but its fingertip sensor does not see it."""


def _distal_contact_n(env: GraspEnv, digit: str) -> float:
    """Normal force (N) of every contact between the digit's distal phalanx and the object."""
    sc = env.unwrapped.scene
    m, d = sc.model, sc.data
    distal, obj = m.body(f"{digit}_distal").id, m.body("object").id
    force = np.zeros(6)
    total = 0.0
    for k in range(d.ncon):
        bodies = {int(m.geom_bodyid[d.contact[k].geom1]), int(m.geom_bodyid[d.contact[k].geom2])}
        if bodies == {distal, obj}:
            mujoco.mj_contactForce(m, d, k, force)
            total += float(force[0])
    return total


@pytest.mark.parametrize("digit", ["index", "thumb"])
@pytest.mark.parametrize("obj", ["glue_jar", "tennis_ball"])
def test_fsr_reads_the_pads_contact(digit: str, obj: str) -> None:
    env = GraspEnv()
    try:
        ctrl = ScriptedController(params=env.params)
        obs, _ = env.reset(seed=0, options={"object": obj})
        ctrl.set_force_limits(env.force_limits)
        for _ in range(CLOSING_STEPS):
            obs, _, term, trunc, _ = env.step(ctrl(obs))
            assert not (term or trunc), "the grasp ended before it had closed"
        pressed_n = _distal_contact_n(env, digit)
        assert pressed_n > 0.3, f"the {digit} does not press the {obj} ({pressed_n:.2f} N)"
        read_n = float(env.unwrapped.scene.fingertip_forces()[FINGERTIP_SENSORS.index(digit)])
        if read_n < 0.3 * pressed_n:
            raise BlindPad(f"the {digit} presses the {obj} with {pressed_n:.2f} N, its FSR "
                           f"reads {read_n:.2f} N")
    finally:
        env.close()
