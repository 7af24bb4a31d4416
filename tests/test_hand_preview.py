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
