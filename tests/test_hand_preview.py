"""The simulation runs on the hand a task names (issue 19): a patient's identified hand, given
as task options, is the hand the MuJoCo scene is compiled with, and a stiff hand closes less
than the default hand for the same commanded force, as its stiffness says. Real parts: the
MuJoCo scene with the firmware core in the loop (`SimDevice`)."""

from __future__ import annotations

import numpy as np
import pytest

from glove.device import (
    LINEAR,
    N_ACTUATORS,
    ActuatorSetpoint,
    Command,
    DeviceError,
    GraspTask,
    Mode,
)
from glove.params import DIGITS
from sim.device import SimDevice
from sim.hand_profile import hand_options
from sim.model import PatientProfile

STIFF = PatientProfile(0.49, 0.327, 0.163, 0.004)   # about Modified Ashworth 2
FORCE_N = 4.0
STEPS = 40   # 4 s of the 10 Hz control: long enough for every digit to come to rest


def _close(dev: SimDevice, options: dict[str, float]) -> tuple[np.ndarray, np.ndarray]:
    """Each digit's stroke (m) and measured force (N) after STEPS periods of the same FORCE
    command on every digit (the thumb's rotation off), on the glue jar, seed 3."""
    dev.reset(GraspTask("cylinder", "glue_jar", seed=3, options=options))
    sp = [ActuatorSetpoint(Mode.FORCE, FORCE_N) if i in LINEAR else ActuatorSetpoint(Mode.OFF)
          for i in range(N_ACTUATORS)]
    for _ in range(STEPS):
        obs = dev.step(Command(tuple(sp)))
    idx = list(LINEAR)
    return np.array(obs.position)[idx], np.array(obs.force)[idx]


@pytest.fixture(scope="module")
def closed() -> dict[str, tuple[np.ndarray, np.ndarray]]:
    dev = SimDevice()
    out = {"default": _close(dev, {})}
    model = dev._active().model
    out["stiff"] = _close(dev, hand_options(STIFF))
    stiff_model = dev._active().model
    out["default again"] = _close(dev, {})
    # The scene was compiled for the hand asked for: its joints carry that stiffness.
    assert stiff_model is not model and dev.hand == PatientProfile()
    k = {j: stiff_model.joint(f"index_{j}").stiffness[0] for j in ("mcp", "pip", "dip")}
    assert k == pytest.approx({"mcp": STIFF.mcp_stiffness_nm_per_rad,
                               "pip": STIFF.pip_stiffness_nm_per_rad,
                               "dip": STIFF.dip_stiffness_nm_per_rad})
    dev.close()
    return out


def test_a_stiff_hand_closes_less_for_the_same_force(closed):
    x0, f0 = closed["default"]
    x1, f1 = closed["stiff"]
    print("stroke mm, default:", np.round(x0 * 1e3, 2), "stiff:", np.round(x1 * 1e3, 2))
    print("force N, default:", np.round(f0, 2), "stiff:", np.round(f1, 2))
    # The firmware's force loop holds the commanded force on both hands ...
    assert np.all(f1 > 0.5 * FORCE_N) and np.all(f0 > 0.5 * FORCE_N)
    # ... and every digit of the stiffer hand reaches a shorter stroke.
    for d, a, b in zip(DIGITS, x0, x1, strict=True):
        assert b < a, f"{d}: {b * 1e3:.2f} mm on the stiff hand, {a * 1e3:.2f} on the default"


def test_the_default_hand_comes_back_when_the_task_names_none(closed):
    np.testing.assert_allclose(closed["default again"][0], closed["default"][0], rtol=0,
                               atol=1e-9)


def test_a_bad_hand_in_the_options_is_refused_naming_the_field():
    dev = SimDevice()
    bad = {**hand_options(STIFF), "pip_stiffness_nm_per_rad": -0.1}
    with pytest.raises(DeviceError, match="pip_stiffness_nm_per_rad must be finite and >= 0"):
        dev.reset(GraspTask("cylinder", "glue_jar", seed=3, options=bad))
    part = {"mcp_stiffness_nm_per_rad": 0.4}
    with pytest.raises(DeviceError, match="missing field 'pip_stiffness_nm_per_rad'"):
        dev.reset(GraspTask("cylinder", "glue_jar", seed=3, options=part))
    dev.close()


def test_a_stored_hand_resting_flexed_is_the_scene_the_preview_compiles(tmp_path):
    """A hand identified about a flexed rest, stored, and asked for as the app's preview asks
    (`app/handlers/trials.py`: the active hand's profile as task options): the scene's finger
    springs rest where the hand does, the thumb's straight."""
    import dataclasses

    from glove.calibration_hand_fit import Estimate, HandIdentification
    from sessions import SessionStore

    est = {k: Estimate(v, 0.9 * v, 1.1 * v, "N·m/rad") for k, v in
           (("mcp", 0.1), ("pip", 0.2 / 3), ("dip", 0.1 / 3), ("damping", 0.002))}
    ident = HandIdentification(status="identified", model="proportional", hand=est,
                               finger_rest_rad=(0.35, 0.17))
    with SessionStore(tmp_path / "s.db") as store:
        store.create_patient("P-0001", "right")
        store.register_glove("EXO-TEST-1", "1.2.0")
        store.add_hand_identification("P-0001", "EXO-TEST-1", ident, operator="dr-a")
        rec = store.active_hand("P-0001")
    assert rec is not None
    hand = PatientProfile(**rec.profile)
    assert dataclasses.astuple(hand)[-2:] == (0.35, 0.17)
    dev = SimDevice()
    dev.reset(GraspTask("cylinder", "glue_jar", seed=3, options=hand_options(hand)))
    m = dev._active().model
    for d in ("index", "middle", "ring", "little"):
        for j, rest in (("mcp", 0.35), ("pip", 0.17), ("dip", 0.17)):
            assert m.qpos_spring[m.jnt_qposadr[m.joint(f"{d}_{j}").id]] == rest, (d, j)
    for j in ("thumb_mcp", "thumb_ip"):
        assert m.qpos_spring[m.jnt_qposadr[m.joint(j).id]] == 0.0
    dev.close()
