"""`exoglove serve`'s options come from AppConfig's fields: no option means the field's own
default, and each option sets its field."""

from __future__ import annotations

import pytest

from app.cli import build_parser
from app.commands.serve import config_from_args
from app.config import AppConfig


def test_no_options_give_app_config_defaults(monkeypatch):
    monkeypatch.delenv("EXOGLOVE_ACCESS_CODE", raising=False)
    assert config_from_args(build_parser().parse_args(["serve"])) == AppConfig()


def test_each_option_sets_its_field(monkeypatch, tmp_path):
    monkeypatch.delenv("EXOGLOVE_ACCESS_CODE", raising=False)
    code = tmp_path / "code"
    code.write_text("a-long-code\n", encoding="utf-8")
    args = build_parser().parse_args([
        "serve", "--host", "0.0.0.0", "--port", "8123", "--db", "/tmp/x.db",
        "--glove", "emulator", "--operator", "ana", "--params", "p.toml",
        "--policy", "scripted", "--trial-seconds", "6.5", "--access-code-file", str(code),
        "--allow-origin", "https://glove.example", "--allow-origin", "http://10.0.0.9:8080",
        "--emulator-hand", "stiff.toml"])
    assert config_from_args(args) == AppConfig(
        host="0.0.0.0", port=8123, db_path="/tmp/x.db", glove="emulator", operator="ana",
        params_path="p.toml", policy_path="scripted", trial_duration_s=6.5,
        access_code="a-long-code",
        allowed_origins=("https://glove.example", "http://10.0.0.9:8080"),
        emulator_hand="stiff.toml")


def test_a_bad_emulator_hand_is_refused_naming_the_file_and_field(tmp_path):
    hand = tmp_path / "hand.toml"
    hand.write_text("mcp_stiffness_nm_per_rad = -0.5\npip_stiffness_nm_per_rad = 0.3\n"
                    "dip_stiffness_nm_per_rad = 0.1\njoint_damping_nms_per_rad = 0.002\n")
    with pytest.raises(ValueError, match=r"hand\.toml.*mcp_stiffness_nm_per_rad must be "
                                         r"finite and >= 0"):
        AppConfig(emulator_hand=str(hand)).validate()
    with pytest.raises(ValueError, match="cannot read the hand file"):
        AppConfig(emulator_hand=str(tmp_path / "missing.toml")).validate()
