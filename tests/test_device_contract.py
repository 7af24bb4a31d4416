"""The device contract: one suite, every `GloveDevice`.

Each device comes as a `Rig` from a maker in `RIGS`: the device, the optional abilities it
claims (`glove.device` Protocols) and the hooks the suite needs where a device has them
(fault injection, pulling the link, seeing the firmware release after close). A new device
(the firmware-in-the-loop plant, say) joins by adding a `RigSpec` there.

What every device must do: nothing moves before reset arms it; reset opens and holds still;
step returns observations in SI units, of the right shape, finite, one control period apart,
echoing the command; a setpoint beyond the device's limits is clamped, never exceeded, and
flagged BAD_COMMAND; stop opens every finger at the safe speed; close releases and leaves a
device that refuses commands; it claims exactly the optional abilities it has, and each
behaves; injected faults are reported.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import pytest

from firmware.emulator_device import EmulatorDevice
from firmware.emulator_process import EmulatorConfig, EmulatorProcess
from glove.device import (
    N_ACTUATORS,
    ActuatorSetpoint,
    Command,
    DeviceError,
    Fault,
    GloveDevice,
    GraspOutcome,
    GraspTask,
    LinkLostError,
    Mode,
    Observation,
    ReportsGraspOutcome,
    ReportsLinkLoss,
    Resettable,
    SnapshotsScene,
)
from glove.params import default_params
from glove.serial_device import SerialConfig
from policy.safety import SafetyLimits
from sim.device import SimDevice
from tests.browser_util import assert_plain_words

ABILITIES: tuple[type, ...] = (Resettable, ReportsLinkLoss, ReportsGraspOutcome, SnapshotsScene)
PARAMS = default_params()
LIMITS = SafetyLimits.for_device(PARAMS)
TASK = GraspTask("cylinder", "glue_jar", seed=3)
INDEX = 1
OPEN_M = 5e-4          # a linear actuator this close to 0 stroke counts as open
STILL_M = 3e-4         # and one that moved less than this did not move


@dataclass
class Rig:
    """One device under the contract and what the suite may do to it besides the contract."""

    device: GloveDevice
    stall: Callable[[int], None] | None = None       # seize an actuator where it is
    pull_link: Callable[[], None] | None = None      # pull the cable (the link drops)
    # Start watching the device side; the check waits until that axis has released.
    watch_release: Callable[[], Callable[[int], bool]] | None = None


@dataclass(frozen=True)
class RigSpec:
    """How to make a rig, and what it claims (known before it is made, to parametrize)."""

    make: Callable[[pytest.FixtureRequest], Rig]
    claims: frozenset[type]
    injects_faults: bool = False


@pytest.fixture(scope="module")
def emulator() -> Iterator[EmulatorProcess]:
    emu = EmulatorProcess(EmulatorConfig(seed=7))
    emu.start()
    yield emu
    emu.stop()


@pytest.fixture(scope="module")
def physics_emulator() -> Iterator[EmulatorProcess]:
    emu = EmulatorProcess(EmulatorConfig(object=TASK.object_name))
    emu.start()
    yield emu
    emu.stop()


def _sim_rig(request: pytest.FixtureRequest) -> Rig:
    del request
    return Rig(SimDevice(PARAMS))


def _emulator_rig(request: pytest.FixtureRequest, physics: bool = False) -> Rig:
    """`EmulatorDevice` (a `SerialDevice`) on the module's emulator (the spring plant, or the
    physics emulator with the task's object in the simulated hand); every injected fault and
    pulled cable is undone when the test ends, for the next one."""
    emu: EmulatorProcess = request.getfixturevalue("physics_emulator" if physics
                                                   else "emulator")

    def stall(axis: int) -> None:
        emu.jam(axis)
        request.addfinalizer(lambda: emu.jam(axis, jammed=False))

    def pull_link() -> None:
        emu.unplug()
        request.addfinalizer(emu.replug)

    def watch_release() -> Callable[[int], bool]:
        mark = len(emu.events)

        def released(axis: int) -> bool:
            deadline = time.monotonic() + 6.0
            while time.monotonic() < deadline:
                if any(e["axis"] == axis for e in emu.events_named("released", after=mark)):
                    return True
                time.sleep(0.05)
            return False
        return released

    device = EmulatorDevice(SerialConfig(emu.port), plant=emu if physics else None)
    return Rig(device, stall=stall, pull_link=pull_link, watch_release=watch_release)


RIGS: dict[str, RigSpec] = {
    "sim": RigSpec(_sim_rig, frozenset({Resettable, ReportsGraspOutcome, SnapshotsScene})),
    "emulator": RigSpec(_emulator_rig, frozenset({Resettable, ReportsLinkLoss}),
                        injects_faults=True),
    "physics_emulator": RigSpec(lambda r: _emulator_rig(r, physics=True),
                                frozenset({Resettable, ReportsLinkLoss, ReportsGraspOutcome,
                                           SnapshotsScene}), injects_faults=True),
}


def rigs(where: Callable[[RigSpec], bool] = lambda s: True) -> list[str]:
    return [name for name, spec in sorted(RIGS.items()) if where(spec)]


def claiming(ability: type) -> list[str]:
    return rigs(lambda s: ability in s.claims)


@pytest.fixture(params=rigs())
def rig(request: pytest.FixtureRequest) -> Iterator[Rig]:
    r = RIGS[request.param].make(request)
    yield r
    r.device.close()


@pytest.fixture
def claims(request: pytest.FixtureRequest, rig: Rig) -> frozenset[type]:
    return RIGS[request.node.callspec.params["rig"]].claims


# --- helpers --------------------------------------------------------------------------------

def one(axis: int, mode: Mode, value: float) -> Command:
    sp = [ActuatorSetpoint(Mode.OFF)] * N_ACTUATORS
    sp[axis] = ActuatorSetpoint(mode, value)
    return Command(tuple(sp))


def assert_si_observation(obs: Observation) -> None:
    """Shape, finiteness and SI magnitudes (m / rad, N / N·m): a value in mm or counts fails."""
    assert len(obs.position) == len(obs.force) == len(obs.speed) == N_ACTUATORS
    assert len(obs.fingertip_force_n) == 2
    values = (*obs.position, *obs.force, *obs.speed, *obs.fingertip_force_n, obs.time_s)
    assert all(math.isfinite(v) for v in values), obs
    span = [hi - lo for lo, hi in zip(LIMITS.position_min, LIMITS.position_max, strict=True)]
    for i, p in enumerate(obs.position):
        assert LIMITS.position_min[i] - 0.05 * span[i] <= p <= (
            LIMITS.position_max[i] + 0.05 * span[i]), (i, obs.position)
    for i, f in enumerate(obs.force):
        assert abs(f) <= LIMITS.force_max[i] * LIMITS.measured_force_margin, (i, obs.force)
    assert all(0.0 <= f < 50.0 for f in obs.fingertip_force_n), obs.fingertip_force_n


def open_fully(device: GloveDevice, axis: int, timeout_s: float = 6.0) -> Observation:
    """Stop until the axis is open; fails past timeout_s (the safe release speed is slow)."""
    obs = device.stop()
    deadline = time.monotonic() + timeout_s
    steps = 0
    while obs.position[axis] > OPEN_M:
        steps += 1
        assert steps * device.control_period_s < timeout_s and time.monotonic() < deadline, (
            f"actuator {axis} not open after {timeout_s} s: {obs.position[axis]:.4g} m")
        obs = device.stop()
    return obs


# --- the contract ---------------------------------------------------------------------------

def test_is_a_glove_device_at_the_papers_rate(rig: Rig) -> None:
    assert isinstance(rig.device, GloveDevice)
    assert rig.device.info.kind in ("sim", "emulator", "hardware")
    assert rig.device.control_period_s == pytest.approx(1.0 / PARAMS.sensors.telemetry_hz)


def test_claims_exactly_the_abilities_it_has(rig: Rig, claims: frozenset[type]) -> None:
    have = {a for a in ABILITIES if isinstance(rig.device, a)}
    assert have == set(claims), (f"claims {sorted(a.__name__ for a in claims)}, has "
                                 f"{sorted(a.__name__ for a in have)}")


def test_nothing_moves_before_reset(rig: Rig) -> None:
    close = one(INDEX, Mode.POSITION, 0.008)
    try:
        first = rig.device.step(close)
    except DeviceError:
        return                                   # refused outright: nothing can move
    obs = first
    for _ in range(5):
        obs = rig.device.step(close)
    assert obs.faults & Fault.NOT_ARMED, obs.faults
    assert obs.position[INDEX] <= first.position[INDEX] + STILL_M


def test_reset_opens_and_holds_still(rig: Rig) -> None:
    obs = rig.device.reset(TASK)
    assert_si_observation(obs)
    assert obs.faults == Fault.NONE, repr(obs.faults)
    assert all(p <= OPEN_M for p in obs.position[:N_ACTUATORS - 1]), obs.position
    for _ in range(5):
        later = rig.device.step(Command.all(Mode.OFF))
    # The linear actuators hold (lead screws). NOTE: the simulated thumb CMC, unpowered,
    # swings from its preshape to its end stop; the emulator's stays: not part of the contract.
    linear = slice(0, N_ACTUATORS - 1)
    assert all(b <= a + STILL_M for a, b in zip(obs.position[linear], later.position[linear],
                                                strict=True)), (obs.position, later.position)


def test_step_observes_in_si_one_period_later(rig: Rig) -> None:
    rig.device.reset(TASK)
    cmd = one(INDEX, Mode.FORCE, 3.0)
    period = rig.device.control_period_s
    prev = rig.device.step(cmd)
    for _ in range(40):                           # close onto the object and settle
        obs = rig.device.step(cmd)
        assert_si_observation(obs)
        assert obs.commanded == cmd
        assert obs.time_s - prev.time_s == pytest.approx(period, abs=0.5 * period)
        prev = obs
    assert 0.001 < obs.position[INDEX] < 0.02     # m of stroke, closed onto the jar
    assert obs.force[INDEX] == pytest.approx(3.0, rel=0.2)   # N
    open_fully(rig.device, INDEX)


def test_setpoints_beyond_the_limits_are_clamped_and_flagged(rig: Rig) -> None:
    rig.device.reset(TASK)
    too_far = LIMITS.position_max[INDEX] * 1.5
    obs = rig.device.step(one(INDEX, Mode.POSITION, too_far))
    assert obs.faults & Fault.BAD_COMMAND
    for _ in range(30):
        obs = rig.device.step(one(INDEX, Mode.POSITION, too_far))
        assert obs.position[INDEX] <= LIMITS.position_max[INDEX] + STILL_M
    too_hard = LIMITS.force_max[INDEX] * 2.0
    for _ in range(20):
        obs = rig.device.step(one(INDEX, Mode.FORCE, too_hard))
        assert obs.faults & Fault.BAD_COMMAND
        assert obs.force[INDEX] <= LIMITS.force_max[INDEX] * LIMITS.measured_force_margin
    obs = rig.device.step(one(INDEX, Mode.FORCE, 2.0))
    assert not obs.faults & Fault.BAD_COMMAND
    open_fully(rig.device, INDEX)


def test_stop_opens_every_finger(rig: Rig) -> None:
    rig.device.reset(TASK)
    for _ in range(20):
        obs = rig.device.step(one(INDEX, Mode.POSITION, 0.006))
    assert obs.position[INDEX] > 0.004
    obs = open_fully(rig.device, INDEX)
    assert_si_observation(obs)
    assert all(p <= OPEN_M for p in obs.position[:N_ACTUATORS - 1]), obs.position


def test_close_releases_and_refuses_commands(rig: Rig) -> None:
    rig.device.reset(TASK)
    for _ in range(15):
        rig.device.step(one(INDEX, Mode.POSITION, 0.005))
    released = rig.watch_release() if rig.watch_release is not None else None
    rig.device.close()
    if released is not None:
        assert released(INDEX), "the device did not release after close"
    with pytest.raises(DeviceError):
        rig.device.step(one(INDEX, Mode.POSITION, 0.005))
    with pytest.raises(DeviceError):
        rig.device.reset(TASK)
    rig.device.close()                            # closing twice is harmless


# --- the optional abilities each device claims ------------------------------------------------

@pytest.mark.parametrize("rig", claiming(ReportsGraspOutcome), indirect=True)
def test_a_grasp_outcome_follows_the_grasp(rig: Rig) -> None:
    dev = rig.device
    assert isinstance(dev, ReportsGraspOutcome)
    dev.reset(TASK)
    assert dev.grasp_outcome() is None            # nothing ran since reset
    for _ in range(10):
        dev.step(Command.all(Mode.OFF))           # never closes: never lifts
    out = dev.grasp_outcome()
    assert isinstance(out, GraspOutcome)
    assert out.success is False and out.max_slip_m == 0.0
    dev.stop()
    assert dev.grasp_outcome() == out             # the release is not part of the grasp
    dev.reset(TASK)
    assert dev.grasp_outcome() is None


@pytest.mark.parametrize("rig", claiming(SnapshotsScene), indirect=True)
def test_a_scene_snapshot_places_the_object_in_the_hand_frame(rig: Rig) -> None:
    dev = rig.device
    assert isinstance(dev, SnapshotsScene)
    dev.reset(TASK)
    snap = dev.scene_snapshot()
    assert set(snap) == {"object_pos_m", "object_wxyz", "hand_lift_m"}
    assert len(snap["object_pos_m"]) == 3 and len(snap["object_wxyz"]) == 4
    assert math.sqrt(sum(x * x for x in snap["object_pos_m"])) < 0.2   # m, near the hand
    assert math.fsum(q * q for q in snap["object_wxyz"]) == pytest.approx(1.0)
    assert math.isfinite(snap["hand_lift_m"])


@pytest.mark.parametrize("rig", claiming(ReportsLinkLoss), indirect=True)
def test_a_lost_link_is_reported(rig: Rig) -> None:
    assert rig.pull_link is not None, "a device with a link needs a pull_link hook to test it"
    dev = rig.device
    assert isinstance(dev, ReportsLinkLoss)
    dev.reset(TASK)
    assert dev.link_loss is None
    rig.pull_link()
    with pytest.raises(LinkLostError):
        for _ in range(20):
            dev.step(one(INDEX, Mode.POSITION, 0.004))
    loss = dev.link_loss
    assert loss is not None and loss.words and loss.detail
    assert_plain_words(loss.words)      # the operator reads them in the alarm
    assert dev.stop().faults & Fault.LINK_LOST   # stop never raises once telemetry was seen


# --- faults ---------------------------------------------------------------------------------

@pytest.mark.parametrize("rig", rigs(lambda s: s.injects_faults), indirect=True)
def test_a_seized_actuator_is_reported_when_it_must_open(rig: Rig) -> None:
    """POSITION drives a blocked digit only gently (a seized one too: it is not a stall), so a
    seized lead screw shows when the digit must open: the release, driven hard and not
    moving, faults STALL."""
    assert rig.stall is not None, "a rig that injects faults needs a stall hook"
    rig.device.reset(TASK)
    for _ in range(5):
        obs = rig.device.step(one(INDEX, Mode.POSITION, 0.004))
    closed = obs.position[INDEX]
    assert closed > 0.002 and not obs.faults & Fault.STALL
    rig.stall(INDEX)
    for _ in range(25):
        obs = rig.device.step(one(INDEX, Mode.RELEASE, 0.0))
        if obs.faults & Fault.STALL:
            break
    assert obs.faults & Fault.STALL, repr(obs.faults)
    assert abs(obs.position[INDEX] - closed) < STILL_M   # it could not open
