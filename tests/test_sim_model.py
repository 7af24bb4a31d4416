"""The MJCF built from the glove parameters: compiles, couples like the kinematics, limits."""

from __future__ import annotations

import mujoco
import numpy as np
import pytest

from glove.device import ACTUATORS
from glove.grasps import GRASP_TYPES, grasp_type
from glove.kinematics import forward, stroke_range
from glove.params import DIGITS, default_params
from sim.coupling import fit_coupling
from sim.model import compile_model
from sim.objects import OBJECT_NAMES, OBJECTS, check_grasp, object_spec
from sim.scene import GraspScene

pytestmark = pytest.mark.numerics   # also run on another FP path: tests/fp_paths.py

P = default_params()


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_model_compiles_for_every_object_and_its_grasp(name: str) -> None:
    spec = object_spec(name)
    scene = GraspScene(P, spec)
    scene.reset(grasp_type(spec.grasp))
    mujoco.mj_step(scene.model, scene.data, nstep=5)
    assert np.all(np.isfinite(scene.data.qpos))
    m = scene.model
    # mj_name2id gives -1 for a missing name (named access raises instead, so an id >= 0
    # check through it can never fail): check each name exists and sits where it should.
    for d in DIGITS:
        site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, f"{d}_tip")
        assert site != -1, f"no site {d}_tip"
        assert m.site_bodyid[site] == m.body(f"{d}_distal").id, f"{d}_tip not on {d}_distal"
    # The FSRs are touch sensors on the thumb and index pads, read as sensordata[0:2]
    # (GraspScene.fingertip_forces) in FINGERTIP_SENSORS order.
    for adr, d in enumerate(("thumb", "index")):
        sensor = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SENSOR, f"{d}_fsr")
        assert sensor != -1, f"no sensor {d}_fsr"
        assert m.sensor_type[sensor] == mujoco.mjtSensor.mjSENS_TOUCH
        assert m.sensor_objtype[sensor] == mujoco.mjtObj.mjOBJ_SITE
        assert m.sensor_objid[sensor] == mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE,
                                                           f"{d}_pad")
        assert m.sensor_adr[sensor] == adr and m.sensor_dim[sensor] == 1
    assert m.opt.timestep <= 0.002 and m.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC


@pytest.mark.parametrize("grasp", GRASP_TYPES)
def test_every_grasp_type_resets_a_scene(grasp: str) -> None:
    scene = GraspScene(P, OBJECTS["tennis_ball"])
    scene.reset(grasp_type(grasp))
    abd = [scene.data.joint(f"{d}_abd").qpos[0] for d in DIGITS]
    assert np.allclose(abd, grasp_type(grasp).abduction_rad, atol=1e-9)


@pytest.mark.parametrize("digit", DIGITS)
def test_coupling_fit_within_one_degree(digit: str) -> None:
    c = fit_coupling(P.digit(digit), P.joint_limits)
    assert c.fit_error_deg < 1.0
    assert c.stroke_max_m == pytest.approx(stroke_range(P.digit(digit), P.joint_limits).max_mm
                                           * 1e-3)


def test_simulated_free_closing_follows_the_kinematics() -> None:
    """Fingers closing in free air (no object) keep MCP/PIP/DIP on the RCHM curve."""
    scene = GraspScene(P, OBJECTS["pen"])
    scene.reset(grasp_type("cylinder"))
    d = scene.data
    d.qpos[scene._obj_q + 2] = -5.0  # the object far away
    scene.set_forces(np.array([8.0] * 5 + [0.0]))
    worst = 0.0
    for _ in range(12):
        scene.step()
        for dg in DIGITS:
            x_mm = float(d.joint(f"{dg}_stroke").qpos[0]) * 1e3
            ref = forward(P.digit(dg), P.joint_limits, [x_mm]).angles_deg()[0]
            names = ("mcp", "ip") if dg == "thumb" else ("mcp", "pip", "dip")
            sim = [np.degrees(d.joint(f"{dg}_{j}").qpos[0]) for j in names]
            refs = [ref[0], ref[2]] if dg == "thumb" else list(ref)
            worst = max(worst, max(abs(a - b) for a, b in zip(sim, refs, strict=True)))
    assert worst < 1.0


def test_actuator_limits_come_from_the_parameters() -> None:
    m = compile_model(P, OBJECTS["glue_jar"])
    a = P.actuators
    for d in DIGITS:
        act = m.actuator(f"{d}_act")
        assert tuple(act.ctrlrange) == (0.0, a.linear_force_max_n)
        assert act.gear[0] == 1.0
        j = m.joint(f"{d}_stroke")
        assert m.dof_damping[j.dofadr[0]] == pytest.approx(a.linear_damping_n_per_m_s)
        assert j.range[1] == pytest.approx(fit_coupling(P.digit(d), P.joint_limits).stroke_max_m,
                                           rel=1e-5)
    cmc = m.actuator("thumb_cmc_act")
    assert tuple(cmc.ctrlrange) == (0.0, a.rotary_torque_max_nm)
    assert m.dof_damping[m.joint("thumb_cmc").dofadr[0]] == pytest.approx(
        a.rotary_damping_nm_per_rad_s)
    assert [m.actuator(i).name for i in range(6)] == [f"{x}_act" for x in ACTUATORS]
    lim = P.joint_limits
    for d in ("index", "middle", "ring", "little"):
        assert m.joint(f"{d}_pip").range[1] <= lim.pip_rad[1] + 0.031


def test_forces_never_exceed_the_limits_under_full_command() -> None:
    scene = GraspScene(P, OBJECTS["heavy_box"])
    scene.reset(grasp_type("tip"))
    scene.set_forces(np.array([50.0] * 5 + [5.0]))  # beyond range: MuJoCo clamps ctrl
    a = P.actuators
    for _ in range(10):
        scene.step()
        f = scene.forces()
        assert np.all(np.abs(f[:5]) <= a.linear_force_max_n + 1e-6)
        assert abs(f[5]) <= a.rotary_torque_max_nm + 1e-6
        pos = scene.positions()
        assert np.all(pos[:5] <= scene.stroke_max_m + 2e-4)


def test_grasp_checks_name_the_problem() -> None:
    with pytest.raises(ValueError, match="unknown object 'teapot'"):
        object_spec("teapot")
    with pytest.raises(ValueError, match="not allowed for object 'pen'.*tripod"):
        check_grasp("pen", "cylinder")


def test_randomization_keeps_inertia_consistent() -> None:
    scene = GraspScene(P, OBJECTS["water_bottle"])
    scene.reset(grasp_type("cylinder"), size_scale=1.1, mass_scale=0.9)
    b = scene.model.body("object").id
    spec = OBJECTS["water_bottle"].scaled(1.1, 0.9)
    assert scene.model.body_mass[b] == pytest.approx(spec.mass_kg)
    assert np.allclose(np.sort(scene.model.body_inertia[b]), np.sort(spec.inertia_diag()),
                       rtol=1e-6)
    assert scene.model.geom("object_geom").size[0] == pytest.approx(spec.size_m[0])


@pytest.mark.parametrize("name", OBJECT_NAMES)
def test_every_object_starts_clear_of_the_hand_over_its_size_range(name: str) -> None:
    """No hand geom starts inside the object, smallest to largest (+-15 %): an object that
    starts inside the hand is thrown out of it by the contact solver (the paper bowl was
    placed 5-11 mm into the thumb's metacarpal and the palm before sim version 2)."""
    spec = object_spec(name)
    scene = GraspScene(P, spec)
    m, d = scene.model, scene.data
    hand = [g for g in range(m.ngeom) if m.geom_contype[g] == 1 and m.geom_bodyid[g] != 0
            and m.body(m.geom_bodyid[g]).rootid == m.body("hand").rootid]
    obj = np.flatnonzero(m.geom_bodyid == m.body("object").id)
    assert hand and obj.size
    for s in (0.85, 1.0, 1.15):
        scene.reset(grasp_type(spec.grasp), s, 1.0)
        gaps = [mujoco.mj_geomDistance(m, d, int(a), int(b), 0.05, None)
                for a in hand for b in obj]
        assert min(gaps) > 0.0, (s, min(gaps))
        assert not scene.digits_touching().any()
