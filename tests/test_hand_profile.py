"""Hand files (sim.hand_profile): PatientProfile from TOML, refused naming the field; the
identification's reference proportion is PatientProfile's; the result round-trips."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import fields

import pytest

import glove.calibration_hand_fit as fit
import sim.model as model
from app.cli import main
from glove.calibration_hand_fit import (
    PROFILE_FIELDS,
    REFERENCE_STIFFNESS,
    REST_FIELDS,
    DigitFit,
    Estimate,
    HandIdentification,
)
from sim.hand_profile import (
    FIELDS,
    HandProfileError,
    hand_profile_toml,
    load_hand_profile,
    write_hand_profile,
)
from sim.model import PatientProfile

STIFF = PatientProfile(0.5, 0.3, 0.15, 0.004)


def _text(**over: object) -> str:
    vals: dict[str, object] = {f: getattr(STIFF, f) for f in FIELDS}
    vals.update(over)
    return "\n".join(f"{k} = {v}" for k, v in vals.items() if v is not None) + "\n"


def test_a_hand_file_loads_as_its_profile_and_writes_back(tmp_path):
    p = tmp_path / "stiff.toml"
    p.write_text(_text())
    assert load_hand_profile(p) == STIFF
    q = write_hand_profile(tmp_path / "again.toml", STIFF, comment="a stiff hand\nMAS 2")
    assert q.read_text().startswith("# a stiff hand\n# MAS 2\n")
    assert load_hand_profile(q) == STIFF
    assert FIELDS == tuple(f.name for f in fields(PatientProfile))


@pytest.mark.parametrize(("over", "field", "why"), [
    ({"mcp_stiffness_nm_per_rad": -0.1}, "mcp_stiffness_nm_per_rad", "finite and >= 0"),
    ({"pip_stiffness_nm_per_rad": "nan"}, "pip_stiffness_nm_per_rad", "finite and >= 0"),
    ({"dip_stiffness_nm_per_rad": "inf"}, "dip_stiffness_nm_per_rad", "finite and >= 0"),
    ({"joint_damping_nms_per_rad": '"stiff"'}, "joint_damping_nms_per_rad", "a number"),
    ({"joint_damping_nms_per_rad": "true"}, "joint_damping_nms_per_rad", "a number"),
    ({"mcp_stiffness_nm_per_rad": None}, "mcp_stiffness_nm_per_rad", "missing field"),
    ({"wrist_stiffness_nm_per_rad": 1.0}, "wrist_stiffness_nm_per_rad", "unknown field"),
])
def test_a_bad_hand_file_is_refused_naming_the_field(tmp_path, over, field, why):
    p = tmp_path / "bad.toml"
    p.write_text(_text(**over))
    with pytest.raises(HandProfileError) as err:
        load_hand_profile(p)
    assert field in str(err.value) and why in str(err.value) and str(p) in str(err.value)


def test_not_toml_and_no_file_are_refused(tmp_path):
    p = tmp_path / "broken.toml"
    p.write_text("mcp_stiffness_nm_per_rad = = 1\n")
    with pytest.raises(HandProfileError, match="not valid TOML"):
        load_hand_profile(p)
    with pytest.raises(HandProfileError, match="cannot read"):
        load_hand_profile(tmp_path / "none.toml")


def test_the_emulator_command_refuses_a_bad_hand_before_launching(tmp_path, capsys):
    p = tmp_path / "neg.toml"
    p.write_text(_text(dip_stiffness_nm_per_rad=-1))
    argv = ["emulator", "--object", "glue_jar", "--hand", str(p), "--duration-s", "1"]
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "dip_stiffness_nm_per_rad" in err and "finite and >= 0" in err
    assert main(["emulator", "--hand", str(p), "--duration-s", "1"]) == 2
    assert "--hand needs --object" in capsys.readouterr().err


def test_calibrate_hand_refuses_a_bad_hand_file_naming_the_field(tmp_path, capsys):
    p = tmp_path / "nan.toml"
    p.write_text(_text(mcp_stiffness_nm_per_rad="nan"))
    argv = ["calibrate", "--glove", "emulator", "--procedure", "hand", "--hand", str(p),
            "--db", str(tmp_path / "s.db"), "--json"]
    assert main(argv) == 2
    assert "mcp_stiffness_nm_per_rad must be finite" in capsys.readouterr().err


def test_the_proportional_model_uses_patient_profiles_proportion():
    d = PatientProfile()
    assert REFERENCE_STIFFNESS == (d.mcp_stiffness_nm_per_rad, d.pip_stiffness_nm_per_rad,
                                   d.dip_stiffness_nm_per_rad)
    assert set(PROFILE_FIELDS.values()) | set(REST_FIELDS) == set(FIELDS)
    assert hand_profile_toml(d).count("=") == len(FIELDS)


def test_the_fit_and_the_model_bound_the_rest_angle_alike():
    assert fit.REST_MAX_RAD == model.REST_MAX_RAD


def test_a_flexed_rest_round_trips_through_a_hand_file(tmp_path):
    hand = dataclasses.replace(STIFF, finger_mcp_rest_rad=0.89, finger_ip_rest_rad=0.52)
    assert load_hand_profile(write_hand_profile(tmp_path / "h.toml", hand)) == hand
    p = tmp_path / "bent.toml"
    p.write_text(_text(finger_ip_rest_rad=1.7))
    with pytest.raises(HandProfileError, match="finger_ip_rest_rad must be at most"):
        load_hand_profile(p)


def test_an_identification_round_trips_through_json_and_gives_a_profile():
    e = Estimate(0.5, 0.45, 0.55, "N·m/rad")
    g = DigitFit("index", {"mcp": e, "pip": e, "dip": e}, Estimate(16.0, 15.0, 17.0, "x"),
                 Estimate(0.002, 0.001, 0.003, "N·m·s/rad"), Estimate(0.6, 0.5, 0.7, "N"),
                 1.5, "force cap", 100, 0.04, 0.02, 5.0, (0.1, 0.2), (1.0, 2.0), (1.1, 2.1))
    ident = HandIdentification("identified", model="proportional",
                               hand={"mcp": e, "pip": e, "dip": e,
                                     "damping": Estimate(0.002, 0.001, 0.003, "N·m·s/rad")},
                               digits=(g,), force_table="nominal", force_scale_rel_sd=0.05)
    back = HandIdentification.from_dict(json.loads(json.dumps(ident.to_dict())))
    assert back == ident
    assert PatientProfile(**back.profile_fields()).mcp_stiffness_nm_per_rad == 0.5
    failed = HandIdentification("failed", reason="STALL", faults=8)
    assert HandIdentification.from_dict(failed.to_dict()) == failed
    with pytest.raises(ValueError, match="failed"):
        failed.profile_fields()
    with pytest.raises(ValueError, match="not finite"):
        HandIdentification("identified", hand={"mcp": Estimate(float("nan"), 0, 1, "")}
                           ).to_dict()
    with pytest.raises(ValueError, match="status must be one of"):
        HandIdentification("done")


def test_the_probes_force_cap_sits_below_positions_current_limit():
    """The sweeps run in POSITION, whose closing current the firmware limits to
    actuators.position_force_share of the force limit: the probe's cap is derived from it,
    with the plan's headroom, and a cap at or above the limit is refused naming the field
    (NOTE: the 0.4 of the force limit the plan once had is above the 0.3 limit)."""
    from dataclasses import replace

    from glove.calibration_hand import CallbackHandRig, HandPlan, HandProcedure
    from glove.params import default_params

    p = default_params()
    share, fmax = p.actuators.position_force_share, p.actuators.linear_force_max_n
    plan = HandPlan()
    assert plan.cap_frac(p) == pytest.approx((1 - plan.position_headroom) * share)
    assert plan.cap_frac(p) * fmax < share * fmax
    for too_high in (share, 0.4):
        with pytest.raises(ValueError, match="force_cap_frac.*position_force_share"):
            HandPlan(force_cap_frac=too_high)
    with pytest.raises(ValueError, match="position_headroom"):
        HandPlan(position_headroom=0.0)
    # A glove whose POSITION limit is lower: the procedure re-checks the plan against it.
    weak = replace(p, actuators=replace(p.actuators, position_force_share=0.1))
    with pytest.raises(ValueError, match="force_cap_frac"):
        HandProcedure(None, CallbackHandRig(), HandPlan(force_cap_frac=0.2),  # type: ignore[arg-type]
                      params=weak)
    proc = HandProcedure(None, CallbackHandRig(), params=weak)  # type: ignore[arg-type]
    assert proc.cap_n == pytest.approx((1 - plan.position_headroom) * 0.1 * fmax)


def test_a_hand_file_written_before_the_rest_angles_rests_at_full_extension(tmp_path):
    p = tmp_path / "old.toml"
    p.write_text(_text(finger_mcp_rest_rad=None, finger_ip_rest_rad=None))
    assert "rest" not in p.read_text()
    hand = load_hand_profile(p)
    assert hand == dataclasses.replace(STIFF, finger_mcp_rest_rad=0.0, finger_ip_rest_rad=0.0)
    p.write_text(_text(finger_ip_rest_rad=None))    # one rest angle without the other
    with pytest.raises(HandProfileError, match="missing field 'finger_ip_rest_rad'"):
        load_hand_profile(p)
