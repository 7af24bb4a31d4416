"""The shipped table of minimum holding forces (`policy.holding_table`): current for the scene,
measured on hands from supple to spastic, refused when stale, reproducible episode by episode,
and read the same way by the warnings the app gives before a grasp that lies beyond a
patient's limits or beyond the glove for the patient's hand."""

from __future__ import annotations

import json
import statistics
from dataclasses import replace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from glove.device import ACTUATORS
from glove.grasps import grasp_type
from glove.limits import limits_of
from glove.params import default_params
from policy.holding_table import (
    STIFFNESS_TOLERANCE_NM_PER_RAD,
    TABLE_MCP_STIFFNESS_NM_PER_RAD,
    TABLE_PATH,
    HoldingTableError,
    assess,
    load,
    save,
    shortfalls,
    table_hand,
)
from sim.model import PatientProfile
from sim.objects import OBJECT_NAMES, object_spec

DEVICE_MAX = tuple(limits_of(default_params()).force_max)


@pytest.fixture(scope="module")
def table():
    return load()


def test_the_shipped_table_covers_every_object_on_every_hand_at_this_scene_version(table):
    assert [h.mcp_stiffness_nm_per_rad for h in table.hands] == \
        list(TABLE_MCP_STIFFNESS_NM_PER_RAD)
    for hand in table.hands:
        assert set(hand.needs) == set(OBJECT_NAMES)
        for need in hand.needs.values():
            assert need.grasp == object_spec(need.object_name).grasp
            assert len(need.fractions) == need.episodes == table.episodes
            held = [f for f in need.fractions if f is not None]
            assert need.held_at_max == len(held)
            assert need.fraction == (statistics.median(held) if held else None)
            assert need.beyond_glove == (2 * len(held) < need.episodes)


def test_a_stiffer_hand_holds_no_more_often_at_the_device_maximum(table):
    """What the table shows of the glove: more stiffness never helps the grasp (summed over
    the objects, so one episode's chance cannot decide it), and the clinical range's spastic
    end is beyond the glove for every object."""
    held = [sum(n.held_at_max for n in h.needs.values()) for h in table.hands]
    assert held == sorted(held, reverse=True), held
    assert all(n.beyond_glove for n in table.hands[-1].needs.values())


@given(st.sampled_from(TABLE_MCP_STIFFNESS_NM_PER_RAD), st.floats(0.0, 1.0))
def test_a_stiffness_is_read_as_the_least_stiff_measured_hand_at_or_above_it(upper, where):
    """Any stiffness between two table hands reads as the upper one (on a table hand, that
    hand); above the stiffest, the stiffest."""
    table = load()
    ks = [h.mcp_stiffness_nm_per_rad for h in table.hands]
    i = ks.index(upper)
    lower = ks[i - 1] if i else 0.0
    mcp = upper - where * 0.999 * (upper - lower)
    assert table.hand_for(mcp).mcp_stiffness_nm_per_rad == upper
    assert table.hand_for(ks[-1] * (1 + where) + 1e-6) is table.hands[-1]


STIFFNESS = st.floats(0.0, 2.0, allow_subnormal=False)


@given(mcp=STIFFNESS, pip=STIFFNESS, dip=STIFFNESS)
def test_an_identified_hand_is_read_on_a_table_hand_as_stiff_in_every_joint(mcp, pip, dip):
    """The measured hand a patient's is read as is at least as stiff in every joint, up to
    the stiffest measured, which a stiffer hand is read as and is told apart by."""
    table = load()
    hand = PatientProfile(mcp, pip, dip)
    need = assess(table, OBJECT_NAMES[0], hand, DEVICE_MAX, DEVICE_MAX)
    assert need.hand is table.hand_of(hand)
    stiffest = table.hands[-1].mcp_stiffness_nm_per_rad
    assert need.stiffer_than_table == (
        need.read_stiffness_nm_per_rad > stiffest + STIFFNESS_TOLERANCE_NM_PER_RAD)
    if need.stiffer_than_table:
        assert need.hand is table.hands[-1]
    else:
        read = table_hand(need.hand.mcp_stiffness_nm_per_rad)
        assert read.mcp_stiffness_nm_per_rad >= mcp * (1 - 1e-9)
        assert read.pip_stiffness_nm_per_rad >= pip * (1 - 1e-9)
        assert read.dip_stiffness_nm_per_rad >= dip * (1 - 1e-9)
    # The least such hand: the next less stiff one is more supple in some joint.
    i = table.hands.index(need.hand)
    if i and not need.stiffer_than_table:
        below = table_hand(table.hands[i - 1].mcp_stiffness_nm_per_rad)
        assert (below.mcp_stiffness_nm_per_rad < mcp or below.pip_stiffness_nm_per_rad < pip
                or below.dip_stiffness_nm_per_rad < dip)


def test_a_hand_stiffness_that_is_not_a_number_or_below_0_is_refused_by_name(table):
    for bad in (-0.1, float("nan"), float("inf")):
        with pytest.raises(ValueError, match="mcp_stiffness_nm_per_rad: expected a finite "
                           "number, 0 or above"):
            table.hand_for(bad)
    assert table.hand_for(0.0) is table.hands[0]
    with pytest.raises(ValueError, match="object: expected one of"):
        assess(table, "teacup", PatientProfile(), DEVICE_MAX, DEVICE_MAX)


def test_a_stale_or_malformed_table_is_refused_by_name(table, tmp_path):
    stale = tmp_path / "stale.json"
    save(replace(table, sim_version="0"), stale)
    with pytest.raises(HoldingTableError, match="sim version 0.*regenerate"):
        load(stale)
    body = json.loads(TABLE_PATH.read_text())
    body["hands"][1]["needs"] = body["hands"][1]["needs"][1:]
    short = tmp_path / "short.json"
    short.write_text(json.dumps(body))
    with pytest.raises(HoldingTableError, match=f"MCP 0.045 N·m/rad: no entry for "
                       f"{OBJECT_NAMES[0]}"):
        load(short)
    body = json.loads(TABLE_PATH.read_text())
    body["hands"] = body["hands"][::-1]
    (tmp_path / "order.json").write_text(json.dumps(body))
    with pytest.raises(HoldingTableError, match="ascending"):
        load(tmp_path / "order.json")
    for hand, field, value, match in ((0, "mcp_stiffness_nm_per_rad", float("nan"),
                                        "finite and above 0"),
                                       (1, "held_at_max", 3, "held_at_max must count"),
                                       (2, "episodes", "x", "episodes must count"),
                                       (3, "fraction", 0.99, "median of the held")):
        body = json.loads(TABLE_PATH.read_text())
        if field == "mcp_stiffness_nm_per_rad":
            body["hands"][hand][field] = value
        else:
            body["hands"][hand]["needs"][0][field] = value
        (tmp_path / "entry.json").write_text(json.dumps(body))
        with pytest.raises(HoldingTableError, match=match):
            load(tmp_path / "entry.json")
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(HoldingTableError, match="not a minimum-holding-force table"):
        load(tmp_path / "bad.json")


@given(obj=st.sampled_from(OBJECT_NAMES), mcp=st.sampled_from(TABLE_MCP_STIFFNESS_NM_PER_RAD),
       fractions=st.lists(st.floats(0.01, 1.0), min_size=len(ACTUATORS),
                          max_size=len(ACTUATORS)))
def test_a_shortfall_is_a_controlled_digit_limited_below_the_need(obj, mcp, fractions):
    table = load()
    limits = tuple(f * m for f, m in zip(fractions, DEVICE_MAX, strict=True))
    got = assess(table, obj, table_hand(mcp), limits, DEVICE_MAX)
    assert got.hand is table.hand_for(mcp) and got.object_need is got.hand.needs[obj]
    found = {s.actuator: s for s in got.shortfalls}
    need = None if got.beyond_glove else got.object_need.fraction
    mask = grasp_type(object_spec(obj).grasp).force_mask
    for a, on, lim, m in zip(ACTUATORS, mask, limits, DEVICE_MAX, strict=True):
        short = need is not None and on and need * m > lim + 1e-9
        assert (a in found) == short, (a, need, lim)
        if short:
            assert found[a].limit == lim and found[a].need == pytest.approx(need * m)
    assert not assess(table, obj, table_hand(mcp), DEVICE_MAX, DEVICE_MAX).shortfalls
    assert got.held_on_supple_hand == (not table.hands[0].needs[obj].beyond_glove)


def test_shortfalls_refuse_limits_of_the_wrong_length(table):
    need = table.hands[0].needs[OBJECT_NAMES[0]]
    with pytest.raises(ValueError, match="patient_limits and device_max need 6 entries"):
        shortfalls(need, DEVICE_MAX[:5], DEVICE_MAX)


@pytest.mark.slow
@pytest.mark.parametrize("mcp", [0.03, 0.15])
def test_an_episode_of_the_table_measures_again_as_shipped(table, mcp):
    """The first glue-jar episode on the default hand and on a stiff one, measured again from
    its seed, gives what the table holds for it (a fraction, and on the stiff hand none
    held): the table is a measurement, not a number typed in. The jar is chosen because its
    episodes measure the same on other CPUs (the 8 g paper bowl's do not: see the README)."""
    from policy.evaluate import episode_seed
    from policy.holding import min_holding_force, probe_env
    from sim.env import GraspEnvCfg

    obj, hand = "glue_jar", table.hand_for(mcp)
    assert hand.mcp_stiffness_nm_per_rad == mcp
    env = probe_env(GraspEnvCfg(patient=table_hand(mcp)))
    try:
        found = min_holding_force(env, episode_seed(table.seed, obj, 0), obj, DEVICE_MAX)
    finally:
        env.close()
    shipped = hand.needs[obj].fractions[0]
    assert (found.fraction is None) == (shipped is None)
    if shipped is not None:
        assert found.fraction == pytest.approx(shipped, rel=1e-9)
