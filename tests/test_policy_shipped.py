"""The shipped policy: small, loads for this glove, and beats the scripted baseline."""

from __future__ import annotations

import json

import pytest

from policy.checkpoint import grasp_obs_layout, load_grasp_policy
from policy.evaluate import evaluate
from policy.learned import LearnedPolicy, load_controller
from policy.scripted import ScriptedController
from policy.train import DEFAULT_POLICY_PATH

EPISODES = 20
"""Per object, the bench's own count (about 4 minutes on two cores). Grasp success in this
sim is chaotic (a 0.1 deg turn of the paper bowl moves the scripted baseline's success by
25 points), so fewer episodes compare noise, not controllers."""
NOISE_EPISODES = 1
"""Allowed shortfall per object, in episodes of EPISODES: on the paper bowl both
controllers succeed on 3 of seeds 0-19, but not on the same ones. The mean over all
objects must still be at least the baseline's."""


def test_shipped_policy_is_small_and_fits_this_build():
    assert DEFAULT_POLICY_PATH.is_file(), "policy/checkpoints/ddpg_grasp.pt is missing"
    assert DEFAULT_POLICY_PATH.stat().st_size < 3_000_000
    pol = load_grasp_policy(DEFAULT_POLICY_PATH)
    assert pol.meta.obs_layout == grasp_obs_layout()
    assert pol.meta.algorithm == "ddpg"
    rec = json.loads(DEFAULT_POLICY_PATH.with_suffix(".json").read_text())
    assert rec["command"].startswith("exoglove train")
    assert rec["seed"] == pol.meta.train["seed"]
    ctrl = load_controller()
    assert ctrl.name == "ddpg" and ctrl.version == pol.meta.version


@pytest.mark.slow
def test_shipped_policy_succeeds_at_least_as_often_as_scripted_on_every_object():
    ours = evaluate(LearnedPolicy.from_path(), episodes=EPISODES, seed=0, name="ddpg")
    base = evaluate(ScriptedController(), episodes=EPISODES, seed=0, name="scripted")
    table = [(o.object, o.success_rate, b.success_rate)
             for o, b in zip(ours.objects, base.objects, strict=True)]
    print("(object, ddpg, scripted):", table)
    slack = NOISE_EPISODES / EPISODES + 1e-9
    worse = [row for row in table if row[1] < row[2] - slack]
    assert not worse, f"shipped policy below scripted on (object, ours, scripted): {worse}"
    mean_ours = sum(r[1] for r in table) / len(table)
    mean_base = sum(r[2] for r in table) / len(table)
    assert mean_ours >= mean_base, (mean_ours, mean_base)
