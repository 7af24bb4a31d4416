"""The ablation benchmark takes away one ingredient of the shipped recipe per variant."""

from __future__ import annotations

import json
from dataclasses import asdict
from pathlib import Path

from bench.bench_ablation import VARIANTS, shipped_recipe
from policy.train import DEFAULT_POLICY_PATH


def _changed(a: dict, b: dict, prefix: str = "") -> set[str]:
    out: set[str] = set()
    for k in a:
        if isinstance(a[k], dict) and isinstance(b[k], dict):
            out |= _changed(a[k], b[k], f"{prefix}{k}.")
        elif a[k] != b[k]:
            out.add(prefix + k)
    return out


def test_each_variant_changes_only_its_ingredient():
    base = shipped_recipe(1, 30_000, Path("x.pt"))
    expected = {
        "shipped": set(),
        "no-demos": {"warm_start", "warm_start_steps"},
        "no-cloning": {"bc_updates"},
        "no-demo-term": {"ddpg.demo_bc_weight"},
        "no-critic-warmup": {"critic_warmup_updates"},
    }
    assert set(VARIANTS) == set(expected)
    for name, make in VARIANTS.items():
        cfg = make(base)
        cfg.validate()
        assert _changed(asdict(base), asdict(cfg)) == expected[name], name


RUN_PREDATES = {"finger_mcp_rest_rad": 0.0, "finger_ip_rest_rad": 0.0}
"""PatientProfile's fields added since the shipped run, and what the model was without them."""


def test_the_recipe_is_the_shipped_runs():
    """The ablation's 'shipped' variant is the configuration the shipped policy's run record
    holds (but for where it writes and the progress bar)."""
    rec = json.loads(DEFAULT_POLICY_PATH.with_suffix(".json").read_text())
    cfg = shipped_recipe(rec["seed"], rec["steps"], Path("x.pt")).to_dict()
    for k in ("out", "progress"):
        cfg.pop(k)
        rec["cfg"].pop(k)
    # Fields the configuration gained after the shipped run, at the value that is the model
    # the run trained on (the hand's springs at rest at 0 rad).
    patient = rec["cfg"]["env_kwargs"]["cfg"]["patient"]
    for k, then in RUN_PREDATES.items():
        assert k not in patient, k
        patient[k] = then
    assert json.loads(json.dumps(cfg)) == rec["cfg"]
