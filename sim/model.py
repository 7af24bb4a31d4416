"""MJCF of the glove, the patient's passive hand and one Table 3 object, built from GloveParams.

Structure (hand frame: x toward the fingertips, y toward the thumb, z dorsal):

    world ── support (pedestal, cradle or holder) ── object (free joint)
      └── hand (slide `wrist_lift`, world z; the sim-only 25 N lift of paper Sec. 4.2.2)
            └── <digit>_base (hinge `<digit>_abd`, passive abduction held by a position servo)
                  ├── <digit>_nut (slide `<digit>_stroke`: the lead-screw actuator, motor 0-13 N)
                  └── <digit>_proximal ── _middle ── _distal (hinges mcp/pip/dip coupled to the
                      stroke by joint equalities whose polycoef are fitted to the RCHM kinematics)
            thumb: thumb_base (abduction) ── thumb_cmc (hinge, motor 0-0.35 N·m) ── metacarpal
                   ── thumb_proximal (mcp) ── thumb_distal (ip, class dip)

Self-contacts of the hand are off by contype/conaffinity (as the paper's Simscape model
does, Sec. 4.1.1), so only hand-object and object-support contacts are computed.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import mujoco
import numpy as np

from glove.device import ROTARY
from glove.limits import limits_of
from glove.params import DIGITS, GloveParams
from sim import layout
from sim.coupling import DigitCoupling, fit_coupling
from sim.objects import ObjectSpec


@dataclass(frozen=True)
class PatientProfile:
    """Passive properties of the patient's fingers (a therapist may change them).

    Each joint's spring pulls it toward its rest angle. The four fingers' rest where a
    relaxed hand rests, with its MCP and its PIP and DIP flexed by `finger_mcp_rest_rad` and
    `finger_ip_rest_rad` (0 rad: full extension, so with no actuator force the hand opens
    slowly); the thumb's rest at 0 rad. Stiffness defaults are of the order measured for
    relaxed finger joints (Kamper et al. 2002, J. Biomech. 35: MCP about 0.02-0.1 N·m/rad at
    small angles); a stiffness measured about a flexed resting angle (MCP 35-64° in stroke
    subjects, Front. Bioeng. Biotechnol. 2020, Table 2) belongs with that angle as its rest.
    """

    mcp_stiffness_nm_per_rad: float = 0.03
    pip_stiffness_nm_per_rad: float = 0.02
    dip_stiffness_nm_per_rad: float = 0.01
    joint_damping_nms_per_rad: float = 0.002
    finger_mcp_rest_rad: float = 0.0
    finger_ip_rest_rad: float = 0.0

    def validate(self) -> None:
        for k, v in vars(self).items():
            if not math.isfinite(v) or v < 0:
                raise ValueError(f"patient profile {k} must be finite and >= 0, got {v}")
        for k in ("finger_mcp_rest_rad", "finger_ip_rest_rad"):
            if getattr(self, k) > REST_MAX_RAD:
                raise ValueError(f"patient profile {k} must be at most {REST_MAX_RAD:.4g} rad "
                                 f"(90°, a finger flexed at right angles), got {getattr(self, k)}")


REST_MAX_RAD = math.pi / 2
"""The most a finger joint's rest angle may be flexed (rad)."""


ACTUATOR_MODELS = ("firmware", "ideal")
DRIVE_MODELS = ("back-drivable", "self-locking")


@dataclass(frozen=True)
class SimCfg:
    """Physics settings of the grasp scene."""

    timestep_s: float = 0.001
    """Physics step (issue: 2 ms or less). NOTE: at 2 ms the light objects (8-13 g bowl,
    pen, matchbox) now and then blew up in the pinch ("Nan, Inf or huge value in QACC",
    or thrown metres away): about 1 episode in 20 on those under the scripted grasp.
    At 1 ms none did in 180 episodes; it costs about twice the simulation time."""
    impratio: float = 10.0
    """Elliptic-cone friction-to-normal impedance ratio: stiff friction, little creep."""
    noslip_iterations: int = 2
    """Post-solve iterations that remove residual slip of held objects."""
    solver_iterations: int = 30
    lift_force_n: float = 25.0
    """Upward force on the wrist once thumb and index touch the object (paper Sec. 4.2.2)."""
    lift_ramp_s: float = 0.5
    """The lift force rises linearly to lift_force_n over this time (a human lifts
    smoothly; a 25 N step at first touch would tear the object out of a forming grip)."""
    lift_damping_n_per_m_s: float = 250.0
    """The arm's damping on the lift: 25 N lifts at a few cm/s, not as a free fall upward."""
    lift_travel_m: float = 0.05
    """Wrist lift travel: the human lifts the hand this far and holds it."""
    hand_height_m: float = 0.30
    """Height of the hand frame above the floor before the lift."""
    abduction_kp_nm_per_rad: float = 100.0
    """Stiff passive abduction (paper Sec. 4.1.1: "set with high stiffness"); in the
    handshake pose the object's weight loads these joints. NOTE: 200 N·m/rad went unstable
    at the 2 ms step (the servo's stiffness is integrated explicitly)."""
    position_kp_n_per_m: float = 10000.0
    """Gain of the position loop of position-held digits (saturates at the 13 N limit)."""
    cmc_position_kp_nm_per_rad: float = 2.0
    nut_mass_kg: float = 0.01
    stroke_armature_kg: float = 2.0
    """Reflected inertia on the stroke. The real 1000:1 gear motor reflects far more (it is
    not back-drivable); 2 kg keeps the 1300 N/(m/s) damping well conditioned against the
    coupling constraints (NOTE: at 0.05 kg the middle finger's couplings went unstable)."""
    finger_armature: float = 2e-5
    coupling_solref: tuple[float, float] = (0.005, 1.0)
    pad_friction: float = 1.5
    """Friction of the glove's silicone finger sleeves; MuJoCo takes the larger of the pair,
    so this sets every hand-object contact. Soft silicone rubber on smooth dry surfaces
    grips at about 1-3 (rubber friction, Persson 2001, J. Chem. Phys. 115). NOTE: at 1.0
    the 13 N actuators' 1-3 N fingertip forces could not carry the 600 g water bottle: the
    scripted grasp held it in 4 of 20 episodes, at 1.5 in 20 of 20 (sim version 3)."""

    actuators: str = "firmware"
    """How the actuators act. "firmware": the firmware's control core drives the glove's
    actuator model (`sim.firmware_rig`: PID loops, 2 Hz current filter, Eq. 18 force
    estimate, motor and lead screw) and MuJoCo is its load; what is measured is what the
    firmware estimates. "ideal": MuJoCo motors apply every commanded force exactly and report
    it as measured (the paper's simulation; kept for comparison)."""
    drive: str = "back-drivable"
    """How the firmware actuators' gear and lead screw take a load. "back-drivable": powered,
    a load the motor cannot hold drives the nut back (the model every figure and the shipped
    tables are made with). "self-locking": the nut moves only the way its motor drives it, as
    the real 1000:1 gear does, and a load the motor cannot move stalls it where it stands
    (`firmware/rig/rig.cpp`, drive_self_locking); `bench.bench_hand_rest` measures it. Unpowered,
    both hold the nut."""
    glove_seed: int = 1
    """Which glove unit the firmware actuators are: the seed of the actuator model's hidden
    constants (motor gain, nonlinearity), as the emulator's --seed."""

    def validate(self) -> None:
        if self.actuators not in ACTUATOR_MODELS:
            raise ValueError(f"actuators must be one of {', '.join(ACTUATOR_MODELS)}, got "
                             f"{self.actuators!r}")
        if self.drive not in DRIVE_MODELS:
            raise ValueError(f"drive must be one of {', '.join(DRIVE_MODELS)}, got "
                             f"{self.drive!r}")
        if self.drive != "back-drivable" and self.actuators != "firmware":
            raise ValueError(f"drive {self.drive!r} is the firmware actuators' model; with "
                             f"actuators {self.actuators!r} leave drive 'back-drivable'")
        if not 0 <= self.glove_seed < 2**32:
            raise ValueError(f"glove_seed must be in 0..{2**32 - 1}, got {self.glove_seed}")
        if not 0 < self.timestep_s <= 0.002:
            raise ValueError(f"timestep_s must be in (0, 0.002] s, got {self.timestep_s}")
        if self.coupling_solref[0] < 2 * self.timestep_s:
            raise ValueError("coupling_solref time constant must be >= 2 physics steps")


# Hand orientation in the world: fingers along world x, thumb up (world z), palm facing +y
# (a "handshake" pose over the support), so the lift is along the hand's y axis.
HAND_QUAT = (math.cos(math.pi / 4), math.sin(math.pi / 4), 0.0, 0.0)
HAND_ROT = np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]])  # hand -> world


def _f(*v: float) -> str:
    return " ".join(f"{x:.6g}" for x in v)


def _unit(v: tuple[float, ...] | np.ndarray) -> np.ndarray:
    a = np.asarray(v, dtype=float)
    return a / np.linalg.norm(a)


def _rotation(axis: np.ndarray, angle: float) -> np.ndarray:
    k = _unit(axis)
    kx = np.array([[0, -k[2], k[1]], [k[2], 0, -k[0]], [-k[1], k[0], 0]])
    return np.eye(3) + math.sin(angle) * kx + (1 - math.cos(angle)) * kx @ kx


def thumb_cmc_axis() -> np.ndarray:
    """The CMC axis (hand frame) turning the abducted metacarpal into the opposed one."""
    return _unit(np.cross(_unit(layout.THUMB_ABDUCTED_META_DIR),
                          _unit(layout.THUMB_OPPOSED_META_DIR)))


def thumb_opposition_rad() -> float:
    """CMC angle at which the thumb is in its opposed pose."""
    c = _unit(layout.THUMB_ABDUCTED_META_DIR) @ _unit(layout.THUMB_OPPOSED_META_DIR)
    return math.acos(float(np.clip(c, -1.0, 1.0)))


def thumb_frame() -> np.ndarray:
    """Thumb frame at CMC angle 0, hand frame columns: x metacarpal, y flexion direction,
    z flexion axis (the thumb's MCP and IP hinge about local z)."""
    x = _unit(layout.THUMB_OPPOSED_META_DIR)
    y = np.asarray(layout.THUMB_OPPOSED_FLEX_DIR, dtype=float)
    y = _unit(y - x * (x @ y))
    opposed = np.stack([x, y, np.cross(x, y)], axis=-1)
    return _rotation(thumb_cmc_axis(), -thumb_opposition_rad()) @ opposed


def _quat_of(rot: np.ndarray) -> tuple[float, ...]:
    q = np.zeros(4)
    mujoco.mju_mat2Quat(q, np.ascontiguousarray(rot).ravel())
    return tuple(q)


@dataclass
class _Xml:
    lines: list[str] = field(default_factory=list)

    def add(self, s: str) -> None:
        self.lines.append(s)


def _springref(digit: str, joint: str, patient: PatientProfile) -> str:
    """The joint's spring rest as an MJCF attribute (none where it rests at 0 rad)."""
    if digit == "thumb":
        return ""
    rest = patient.finger_mcp_rest_rad if joint == "mcp" else patient.finger_ip_rest_rad
    return f' springref="{rest!r}"' if rest else ""


def _phalanges(x: _Xml, digit: str, c: DigitCoupling, params: GloveParams, frame_quat: str,
               patient: PatientProfile) -> None:
    link = params.digit(digit)
    r = layout.FINGER_RADIUS_M[digit]
    plate = r + layout.LINK_PLATE_HALF_T_M + 0.001
    lens = [link.l_p * 1e-3] + ([link.l_m * 1e-3] if link.l_m else []) + [link.l_d * 1e-3]
    joints = ["mcp", "pip", "dip"] if link.l_m else ["mcp", "ip"]
    classes = ["mcp", "pip", "dip"] if link.l_m else ["mcp", "dip"]
    maxes = [c.angle_max_rad[0]] + ([c.angle_max_rad[1]] if link.l_m else []) + [
        c.angle_max_rad[2]]
    names = ["proximal", "middle", "distal"] if link.l_m else ["proximal", "distal"]
    pos = "0 0 0"
    for i, (name, jn, cls, ln, amax) in enumerate(zip(names, joints, classes, lens, maxes,
                                                      strict=True)):
        q = f' quat="{frame_quat}"' if i == 0 and frame_quat else ""
        x.add(f'<body name="{digit}_{name}" pos="{pos}"{q}>')
        axis = ' axis="0 0 1"' if digit == "thumb" else ""
        x.add(f'<joint name="{digit}_{jn}" class="{cls}"{axis} '
              f'range="-0.03 {amax + 0.03:.6g}"{_springref(digit, jn, patient)}/>')
        last = i == len(names) - 1
        if last:
            x.add(f'<geom name="{digit}_{name}_collision" class="fingertip" type="capsule" '
                  f'fromto="0 0 0 {ln - r:.6g} 0 0" size="{r:.6g}"/>')
            x.add(f'<site name="{digit}_tip" pos="{ln:.6g} 0 0" size="0.002"/>')
            # The pad faces where the digit presses: the fingers flex about y and press
            # with -z, the thumb flexes about z and presses with +y.
            pad_y, pad_z = (0.5 * r, 0.0) if digit == "thumb" else (0.0, -0.5 * r)
            x.add(f'<site name="{digit}_pad" class="pad" '
                  f'pos="{ln - r:.6g} {pad_y:.6g} {pad_z:.6g}" '
                  f'size="{0.9 * r:.6g} {0.9 * r:.6g} {0.9 * r:.6g}"/>')
        else:
            x.add(f'<geom name="{digit}_{name}_collision" class="collision" type="capsule" '
                  f'fromto="0 0 0 {ln:.6g} 0 0" size="{r:.6g}"/>')
        x.add(f'<geom class="visual" type="box" pos="{ln / 2:.6g} 0 {plate:.6g}" '
              f'size="{ln / 2 * 0.8:.6g} {0.6 * r:.6g} {layout.LINK_PLATE_HALF_T_M}" '
              f'material="glove"/>')
        pos = f"{ln:.6g} 0 0"
    for _ in names:
        x.add("</body>")


def build_mjcf(params: GloveParams, obj: ObjectSpec, patient: PatientProfile | None = None,
               cfg: SimCfg | None = None) -> str:
    """The scene's MJCF text for one object (nominal size; randomization edits the model)."""
    patient = patient or PatientProfile()
    cfg = cfg or SimCfg()
    patient.validate()
    cfg.validate()
    act = params.actuators
    dev = limits_of(params)
    cmc_range = _f(dev.position_min[ROTARY], dev.position_max[ROTARY])
    couplings = {d: fit_coupling(params.digit(d), params.joint_limits) for d in DIGITS}
    x = _Xml()
    a = x.add
    a('<mujoco model="exoglove_grasp">')
    a('<compiler angle="radian" autolimits="true"/>')
    a(f'<option timestep="{cfg.timestep_s}" integrator="implicitfast" cone="elliptic" '
      f'impratio="{cfg.impratio}" noslip_iterations="{cfg.noslip_iterations}" '
      f'iterations="{cfg.solver_iterations}" ls_iterations="10">')
    # NOTE: the support's geoms are re-posed per episode; the compiled mid-phase BVH would
    # keep their compile-time boxes and miss the contacts, so the mid-phase is off.
    a('<flag warmstart="enable" midphase="disable"/></option>')
    a('<size memory="4M"/>')
    a('<visual><global offwidth="640" offheight="480"/></visual>')
    a('<asset><material name="glove" rgba="0.15 0.15 0.18 1"/>'
      '<material name="skin" rgba="0.87 0.72 0.62 1"/>'
      '<material name="object" rgba="0.2 0.5 0.85 1"/>'
      '<material name="support" rgba="0.55 0.5 0.45 1"/>'
      '<texture name="grid" type="2d" builtin="checker" width="256" height="256" '
      'rgb1="0.9 0.9 0.9" rgb2="0.8 0.8 0.8"/>'
      '<material name="floor" texture="grid" texrepeat="8 8"/></asset>')
    # Classes: contype 1 / conaffinity 0 on the hand, so it touches only the object.
    lim = params.joint_limits
    a('<default>')
    a('<default class="glove">')
    a(f'<geom contype="1" conaffinity="0" condim="3" friction="{cfg.pad_friction} 0.005 0.0001"'
      f' solref="0.006 1" solimp="0.95 0.99 0.001" material="skin" density="'
      f'{layout.FINGER_DENSITY}"/>')
    a(f'<joint type="hinge" axis="0 1 0" armature="{cfg.finger_armature}" '
      f'damping="{patient.joint_damping_nms_per_rad}"/>')
    a('<site group="4" rgba="1 0 0 0.3"/>')
    a('<default class="visual"><geom contype="0" conaffinity="0" group="2" density="0"/>'
      '</default>')
    a('<default class="collision"><geom group="3"/></default>')
    a(f'<default class="fingertip"><geom group="3" condim="4" priority="1" '
      f'friction="{cfg.pad_friction} 0.005 0.0001" solref="0.006 1"/></default>')
    a('<default class="pad"><site type="ellipsoid" group="4"/></default>')
    a(f'<default class="mcp"><joint stiffness="{patient.mcp_stiffness_nm_per_rad}" '
      f'range="{_f(*lim.mcp_rad)}"/></default>')
    a(f'<default class="pip"><joint stiffness="{patient.pip_stiffness_nm_per_rad}" '
      f'range="{_f(*lim.pip_rad)}"/></default>')
    a(f'<default class="dip"><joint stiffness="{patient.dip_stiffness_nm_per_rad}" '
      f'range="{_f(*lim.dip_rad)}"/></default>')
    a(f'<default class="cmc"><joint damping="{act.rotary_damping_nm_per_rad_s}" '
      f'range="{cmc_range}" armature="1e-4"/></default>')
    a(f'<default class="stroke"><joint type="slide" axis="1 0 0" '
      f'damping="{act.linear_damping_n_per_m_s}" armature="{cfg.stroke_armature_kg}"/>'
      '</default>')
    a('<default class="abduction"><joint axis="0 0 1" damping="0.05" armature="1e-4"/>'
      '</default>')
    a('</default>')
    a('<default class="object"><geom contype="0" conaffinity="3" condim="4" '
      'solref="0.006 1" solimp="0.95 0.99 0.001" material="object"/></default>')
    # priority 2: the support's own friction applies (the pen holder's walls are slippery).
    a('<default class="support"><geom contype="2" conaffinity="0" condim="3" priority="2" '
      'friction="0.6 0.005 0.0001" material="support"/></default>')
    a('</default>')

    a('<worldbody>')
    a('<light pos="0 -0.3 0.9" dir="0 0.3 -1" directional="true"/>')
    a('<geom name="floor" type="plane" size="0.6 0.6 0.01" material="floor" contype="2" '
      'conaffinity="0"/>')
    a('<camera name="preview" pos="0.05 0.45 0.42" xyaxes="-1 0 0 0 -0.45 0.89"/>')
    # Support: geoms whose sizes `GraspScene` sets per episode.
    a('<body name="support" mocap="true">')  # mocap: geoms re-posed per episode
    a('<geom name="support_pedestal" class="support" type="box" size="0.01 0.01 0.01"/>')
    for i in range(3):
        a(f'<geom name="support_cradle{i}" class="support" type="sphere" size="0.004"/>')
    for i in range(4):
        a(f'<geom name="support_wall{i}" class="support" type="box" size="0.001 0.001 0.001" '
          'friction="0.05 0.005 0.0001"/>')
    a('</body>')
    # Object.
    a('<body name="object" pos="0.05 0.05 0.2">')
    a('<freejoint name="object_free"/>')
    _object_geoms(x, obj)
    a('<site name="object_center" size="0.003" group="4"/>')
    a('</body>')

    # Hand.
    hz = cfg.hand_height_m
    px, py, pz = layout.PALM_X_M, layout.PALM_Y_M, layout.PALM_Z_M
    a(f'<body name="hand" pos="0 0 {hz}" quat="{_f(*HAND_QUAT)}" childclass="glove">')
    a(f'<inertial pos="{(px[0] + px[1]) / 2:.6g} 0 0" mass="'
      f'{layout.PALM_MASS_KG + params.glove_mass_g * 1e-3:.6g}" diaginertia="1e-3 1e-3 1e-3"/>')
    a(f'<joint name="wrist_lift" type="slide" axis="0 1 0" range="0 {cfg.lift_travel_m}" '
      f'damping="{cfg.lift_damping_n_per_m_s}" stiffness="0" armature="0"/>')
    a(f'<geom name="palm_collision" class="collision" type="box" '
      f'pos="{_f((px[0] + px[1]) / 2, (py[0] + py[1]) / 2, (pz[0] + pz[1]) / 2)}" '
      f'size="{_f((px[1] - px[0]) / 2, (py[1] - py[0]) / 2, (pz[1] - pz[0]) / 2)}" '
      'density="0"/>')
    a('<site name="hand_ref" size="0.003" group="4"/>')
    for d in DIGITS:
        m = params.mounts[d]
        mpos = np.asarray(m.mcp_mm) * 1e-3
        c = couplings[d]
        a(f'<body name="{d}_base" pos="{_f(*mpos)}">')
        a(f'<joint name="{d}_abd" class="abduction" range="{_f(*m.abduction_rad)}"/>')
        a('<inertial pos="0 0 0" mass="0.02" diaginertia="2e-6 2e-6 2e-6"/>')
        if d == "thumb":
            rot = thumb_frame()
            a(f'<body name="thumb_metacarpal" quat="{_f(*_quat_of(rot))}">')
            ax = thumb_cmc_axis() @ rot  # CMC axis in the thumb frame
            a(f'<joint name="thumb_cmc" class="cmc" axis="{_f(*ax)}"/>')
            a('<inertial pos="0.02 0 0" mass="0.03" diaginertia="5e-6 5e-6 5e-6"/>')
            lm = params.thumb_cmc.l_c2_c3_mm * 1e-3
            r = layout.FINGER_RADIUS_M["thumb"]
            a(f'<geom name="thumb_metacarpal_collision" class="collision" type="capsule" '
              f'fromto="0 0 0 {lm:.6g} 0 0" size="{1.2 * r:.6g}"/>')
            _nut(x, d, cfg, params, pos=f"{lm * 0.4:.6g} 0 {r + 0.006:.6g}")
            x.add(f'<body name="thumb_mcp_frame" pos="{lm:.6g} 0 0">')
            _phalanges(x, d, c, params, "", patient)
            x.add("</body>")
            a("</body>")
        else:
            r = layout.FINGER_RADIUS_M[d]
            hx, hy, hzz = layout.HOUSING_HALF_M
            a(f'<geom class="visual" type="box" pos="{-hx - 0.004:.6g} 0 {r + hzz + 0.004:.6g}" '
              f'size="{_f(hx, hy, hzz)}" material="glove"/>')
            _nut(x, d, cfg, params, pos=f"{-0.008:.6g} 0 {r + 2 * hzz + 0.006:.6g}")
            _phalanges(x, d, c, params, "", patient)
        a("</body>")
    a("</body>")
    a("</worldbody>")

    a("<equality>")
    s = cfg.coupling_solref
    for d in DIGITS:
        c = couplings[d]
        pairs = [("mcp", c.mcp), ("dip" if d != "thumb" else "ip", c.dip)]
        if c.pip is not None:
            pairs.insert(1, ("pip", c.pip))
        for jn, coef in pairs:
            a(f'<joint name="{d}_{jn}_coupling" joint1="{d}_{jn}" joint2="{d}_stroke" '
              f'polycoef="{_f(*coef)}" solref="{_f(*s)}"/>')
    a("</equality>")

    fmax, tmax = dev.linear_force_max_n, dev.rotary_torque_max_nm
    a("<actuator>")
    # Force actuators first, in ACTUATORS order, so ctrl[0:6] is the policy's command.
    for d in DIGITS:
        a(f'<motor name="{d}_act" joint="{d}_stroke" gear="1" ctrlrange="0 {fmax}"/>')
    a(f'<motor name="thumb_cmc_act" joint="thumb_cmc" gear="1" ctrlrange="0 {tmax}"/>')
    # Position loops (gain 0 unless the grasp mask or a Command asks for position control).
    for d, stroke_m in zip(DIGITS, dev.stroke_max_m, strict=True):
        a(f'<position name="{d}_pos" joint="{d}_stroke" kp="0" '
          f'ctrlrange="0 {stroke_m:.6g}" forcerange="{-fmax} {fmax}"/>')
    a(f'<position name="thumb_cmc_pos" joint="thumb_cmc" kp="0" '
      f'ctrlrange="{cmc_range}" forcerange="{-tmax} {tmax}"/>')
    for d in DIGITS:
        lo, hi = params.mounts[d].abduction_rad
        a(f'<position name="{d}_abd_pos" joint="{d}_abd" kp="{cfg.abduction_kp_nm_per_rad}" '
          f'ctrlrange="{_f(lo, hi)}"/>')
    a(f'<motor name="lift" joint="wrist_lift" gear="1" ctrlrange="0 {cfg.lift_force_n}"/>')
    a("</actuator>")

    a("<sensor>")
    a('<touch name="thumb_fsr" site="thumb_pad"/>')
    a('<touch name="index_fsr" site="index_pad"/>')
    a("</sensor>")
    a("</mujoco>")
    return "\n".join(x.lines)


def _nut(x: _Xml, d: str, cfg: SimCfg, params: GloveParams, pos: str) -> None:
    stroke_m = limits_of(params).stroke_max_m[DIGITS.index(d)]
    x.add(f'<body name="{d}_nut" pos="{pos}">')
    x.add(f'<joint name="{d}_stroke" class="stroke" range="0 {stroke_m:.6g}"/>')
    x.add('<geom class="visual" type="box" size="0.004 0.004 0.003" material="glove"/>')
    x.add(f'<inertial pos="0 0 0" mass="{cfg.nut_mass_kg}" diaginertia="1e-6 1e-6 1e-6"/>')
    x.add("</body>")


def _object_geoms(x: _Xml, obj: ObjectSpec) -> None:
    if obj.name == "paper_bowl":
        # A thin base and an octagonal rim wall: a bowl whose rim can be pinched.
        r, hh = obj.size_m
        wall_h = layout.BOWL_WALL_HEIGHT_M
        t = 0.0015
        x.add(f'<geom name="object_base" class="object" type="cylinder" size="{r * 0.7:.6g} '
              f'{t:.6g}" pos="0 0 {-hh + t:.6g}" mass="{obj.mass_kg * 0.3:.6g}" '
              f'friction="{obj.friction} 0.005 0.0001"/>')
        n = 8
        seg = 2 * r * math.tan(math.pi / n) / 2
        for i in range(n):
            ang = 2 * math.pi * i / n
            q = (math.cos(ang / 2), 0, 0, math.sin(ang / 2))
            x.add(f'<geom name="object_wall{i}" class="object" type="box" '
                  f'pos="{r * math.cos(ang):.6g} {r * math.sin(ang):.6g} {-hh + wall_h / 2:.6g}"'
                  f' quat="{_f(*q)}" size="{t:.6g} {seg:.6g} {wall_h / 2:.6g}" '
                  f'mass="{obj.mass_kg * 0.7 / n:.6g}" friction="{obj.friction} 0.005 0.0001"/>')
        return
    size = _f(*obj.size_m)
    x.add(f'<geom name="object_geom" class="object" type="{obj.shape}" size="{size}" '
          f'mass="{obj.mass_kg}" friction="{obj.friction} 0.005 0.0001"/>')


def compile_model(params: GloveParams, obj: ObjectSpec, patient: PatientProfile | None = None,
                  cfg: SimCfg | None = None) -> mujoco.MjModel:
    return mujoco.MjModel.from_xml_string(build_mjcf(params, obj, patient, cfg))

