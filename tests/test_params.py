"""Glove parameter file: Tables 1-2 load into typed dataclasses; bad files are refused clearly."""

from __future__ import annotations

import math
from importlib import resources
from pathlib import Path

import pytest

from glove.params import DIGITS, ParamsError, load_params

pytestmark = pytest.mark.numerics   # also run on another FP path: tests/fp_paths.py

SHIPPED = (resources.files("glove") / "data" / "glove_params.toml").read_text()


def test_tables_1_and_2_load(params):
    assert set(params.digits) == set(DIGITS)
    index = params.digit("index")
    assert (index.l_p, index.l_m, index.l_d) == (50.0, 27.2, 26.4)         # Table 1
    assert index.l_mcp_1 == 13.0 and index.h_mcp == 16.7                   # Table 2
    assert math.isclose(math.degrees(index.alpha_dip_1), 45.0)
    thumb = params.digit("thumb")
    assert thumb.is_thumb and thumb.l_m is None and thumb.l_c == 52.0
    # Table 2 prints beta_C1 twice; the second triple is beta_C2 (DESIGN.md).
    assert [round(math.degrees(b), 1) for b in params.thumb_cmc.beta_c2_rad] == [115.7, 170.4, 38.6]
    assert params.actuators.linear_force_max_n == 13.0
    assert params.actuators.rotary_torque_max_nm == 0.35


def _write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "bad.toml"
    p.write_text(text)
    return p


@pytest.mark.parametrize("old, new, field", [
    ("l_mcp_1 = 13.0\n", "", "digits.index.l_mcp_1"),                       # missing field
    ("l_mcp_1 = 13.0", "l_mcp_1 = -13.0", "digits.index.l_mcp_1"),          # negative length
    ("alpha_mcp_1 = 17.1", "alpha_mcp_1 = 123.0", "digits.index.alpha_mcp_1"),  # angle range
    ("mcp = [0.0, 90.0]", "mcp = [90.0, 0.0]", "joint_limits_deg.mcp"),
    ("l_p = 50.0", 'l_p = "fifty"', "digits.index.l_p"),
    ("linear_force_max_n = 13.0", "linear_force_max_n = 0", "actuators.linear_force_max_n"),
    ("position_force_share = 0.3", "position_force_share = 0.0",
     "actuators.position_force_share"),
    ("position_force_share = 0.3", "position_force_share = 1.5",
     "actuators.position_force_share"),
    ("position_force_share = 0.3\n", "", "actuators.position_force_share"),
    ("force_current_margin = 0.1", "force_current_margin = -0.1",
     "actuators.force_current_margin"),
    ("force_current_margin = 0.1", 'force_current_margin = "ten"',
     "actuators.force_current_margin"),
])
def test_bad_file_names_field_and_file(tmp_path, old, new, field):
    assert old in SHIPPED
    path = _write(tmp_path, SHIPPED.replace(old, new, 1))
    with pytest.raises(ParamsError) as err:
        load_params(path)
    assert field in str(err.value) and str(path) in str(err.value)


def test_missing_or_broken_file(tmp_path):
    with pytest.raises(ParamsError, match="not found"):
        load_params(tmp_path / "nope.toml")
    with pytest.raises(ParamsError, match="not valid TOML"):
        load_params(_write(tmp_path, "[meta\nname="))
