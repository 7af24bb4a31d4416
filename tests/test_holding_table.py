"""The shipped table of minimum holding forces (`policy.holding_table`): current for the scene,
refused when stale, reproducible episode by episode, and read the same way by the warning the
app gives before a grasp that lies beyond a patient's limits."""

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
    TABLE_PATH,
    HoldingTableError,
    load,
    save,
    shortfalls,
)
from sim.objects import OBJECT_NAMES, object_spec

DEVICE_MAX = tuple(limits_of(default_params()).force_max)


@pytest.fixture(scope="module")
def table():
    return load()


def test_the_shipped_table_covers_every_object_at_this_scene_version(table):
    assert set(table.needs) == set(OBJECT_NAMES)
    for need in table.needs.values():
        assert need.grasp == object_spec(need.object_name).grasp
        assert len(need.fractions) == need.episodes == table.episodes
        held = [f for f in need.fractions if f is not None]
        assert need.held_at_max == len(held)
        assert need.fraction == (statistics.median(held) if held else None)


def test_a_stale_or_malformed_table_is_refused_by_name(table, tmp_path):
    stale = tmp_path / "stale.json"
    save(replace(table, sim_version="0"), stale)
    with pytest.raises(HoldingTableError, match="sim version 0.*regenerate"):
        load(stale)
    body = json.loads(TABLE_PATH.read_text())
    body["needs"] = body["needs"][1:]
    short = tmp_path / "short.json"
    short.write_text(json.dumps(body))
    with pytest.raises(HoldingTableError, match=f"no entry for {OBJECT_NAMES[0]}"):
        load(short)
    (tmp_path / "bad.json").write_text("{")
    with pytest.raises(HoldingTableError, match="not a minimum-holding-force table"):
        load(tmp_path / "bad.json")


@given(obj=st.sampled_from(OBJECT_NAMES),
       fractions=st.lists(st.floats(0.01, 1.0), min_size=len(ACTUATORS),
                          max_size=len(ACTUATORS)))
def test_a_shortfall_is_a_controlled_digit_limited_below_the_need(obj, fractions):
    table = load()
    limits = tuple(f * m for f, m in zip(fractions, DEVICE_MAX, strict=True))
    found = {s.actuator: s for s in shortfalls(table, obj, limits, DEVICE_MAX)}
    need = table.needs[obj].fraction
    mask = grasp_type(object_spec(obj).grasp).force_mask
    for a, on, lim, m in zip(ACTUATORS, mask, limits, DEVICE_MAX, strict=True):
        short = need is not None and on and need * m > lim + 1e-9
        assert (a in found) == short, (a, need, lim)
        if short:
            assert found[a].limit == lim and found[a].need == pytest.approx(need * m)
    assert not shortfalls(table, obj, DEVICE_MAX, DEVICE_MAX)


def test_shortfalls_refuse_limits_of_the_wrong_length(table):
    with pytest.raises(ValueError, match="patient_limits and device_max need 6 entries"):
        shortfalls(table, OBJECT_NAMES[0], DEVICE_MAX[:5], DEVICE_MAX)


@pytest.mark.slow
def test_an_episode_of_the_table_measures_again_as_shipped(table):
    """The first episode of one object, measured again from its seed, gives the fraction the
    table holds for it: the table is a measurement, not a number typed in."""
    from policy.evaluate import episode_seed
    from policy.holding import min_holding_force, probe_env

    obj = "glue_jar"
    env = probe_env()
    try:
        found = min_holding_force(env, episode_seed(table.seed, obj, 0), obj, DEVICE_MAX)
    finally:
        env.close()
    assert found.fraction == pytest.approx(table.needs[obj].fractions[0], rel=1e-9)
