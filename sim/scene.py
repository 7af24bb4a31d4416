"""One grasp scene: the compiled model of one object, per-episode randomization, placement,
actuator commands and the measurements the environment and the SimDevice read.

Control is applied at the control period (0.1 s, paper 10 Hz) as `frame_skip` physics steps.
With firmware actuators (`SimCfg.actuators`, the default) each step runs through
`sim.firmware_rig`: the firmware's own control core drives the actuator model and the hand and
object push back on the nuts; positions, speeds, forces and fingertip forces are what the
firmware measures. With ideal actuators MuJoCo motors apply the commanded force and report it.
The 25 N lift starts at the first control boundary at which thumb
and index both touch the object (paper Sec. 4.2.2); slip is the object's displacement in
the hand frame since that moment.

The physics emulator (`sim.emulator`) drives the same scene in link mode: the firmware's
commands come over its pseudo-terminal, physics follows the wall clock in short chunks
(`advance`), and the control boundaries fall every `frame_skip` physics steps since reset as
they do for `step`. A placement there keeps the firmware running (`reset(keep_firmware=True)`),
and one firmware rig serves every object's scene (`GraspScene(rig=...)`).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import mujoco
import numpy as np

from glove.device import ACTUATORS, FINGERTIP_SENSORS, LINEAR, N_ACTUATORS, ROTARY, Mode
from glove.grasps import GraspType
from glove.limits import limits_of
from glove.params import DIGITS, GloveParams
from sim import layout
from sim.coupling import fit_coupling
from sim.firmware_rig import FirmwareRig, RigState
from sim.model import HAND_ROT, PatientProfile, SimCfg, compile_model, thumb_opposition_rad
from sim.objects import ObjectSpec

_CONTACT_NONE, _CONTACT_THUMB, _CONTACT_INDEX = 0, 1, 2  # geom codes: 1 + digit index


@dataclass(frozen=True)
class EpisodeVariation:
    """What the robust suite (`sim.suite`) varies in a scene at reset: candidate placement
    offsets (dx, dy m in the world's horizontal plane, yaw rad about world z), tried in
    order until one starts clear of the hand (the last is used regardless), hand-object
    friction and passive finger stiffness as multiples of nominal."""

    placements: tuple[tuple[float, float, float], ...] = ((0.0, 0.0, 0.0),)
    friction_scale: float = 1.0
    stiffness_scale: float = 1.0

    def __post_init__(self) -> None:
        if not self.placements:
            raise ValueError("EpisodeVariation placements must hold at least one offset")


@dataclass(frozen=True)
class Placement:
    """Where the object sits: its centre in the hand frame (m) and its world orientation."""

    center_hand_m: tuple[float, float, float]
    quat_world: tuple[float, float, float, float]


def placement(spec: ObjectSpec, pinch: PinchGeometry | None = None) -> Placement:
    """Object pose for its grasp type, from its size (fingers open, object within reach).

    These are the grasps' natural spots, where a therapist aims, from the hand's geometry
    alone (never from a controller's results): power grasps (cylinder, sphere) put the object
    against the palm under the MCP heads, just clear of it; precision grasps put it where the
    opposed thumb tip and the index tip meet with the object's width between them
    (`PinchGeometry`), its thin side across the pinch (the bowl's rim, its body reaching out
    as `layout.BOWL_BODY_ANGLE_RAD` says).
    """
    palm_z = layout.PALM_Z_M[0]
    upright = (1.0, 0.0, 0.0, 0.0)
    if spec.grasp in ("cylinder", "sphere"):
        r = spec.size_m[0]
        y = 0.0 if spec.grasp == "cylinder" else 0.004
        x = layout.POWER_GRASP_X_M
        return Placement((x, y, palm_z - r - layout.POWER_GRASP_GAP_M), upright)
    if pinch is None:
        raise ValueError("precision grasps need the hand's pinch geometry")
    width = pinch_width_m(spec)
    center, axis = pinch.center_for(width)
    # Turn the object about world z so its x axis (its pinched side) lies along the pinch.
    ax_w = HAND_ROT @ axis
    yaw = math.atan2(ax_w[1], ax_w[0])
    quat = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
    if spec.name == "paper_bowl":
        # The bowl's rim wall (at +x of the bowl frame after the turn) sits in the pinch and
        # its centre lies at -x: toward (cos a, 0, -sin a) in the hand frame, a the body
        # angle, which is world yaw a - pi (HAND_ROT maps hand (x, 0, z) to world (x, -z)).
        yaw = layout.BOWL_BODY_ANGLE_RAD - math.pi
        quat = (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2))
        r, hh = spec.size_m
        rim_top = layout.BOWL_RIM_ABOVE_PINCH_M + hh - spec_bowl_wall_height(spec)
        c = np.asarray(center)
        # Bowl centre inside its pinched wall, level with the pinch.
        c_w_off = -r * np.array([math.cos(yaw), math.sin(yaw), 0.0])
        off_h = HAND_ROT.T @ c_w_off
        return Placement((float(c[0] + off_h[0]), float(c[1] + rim_top),
                          float(c[2] + off_h[2])), quat)
    return Placement(tuple(map(float, center)), quat)  # type: ignore[arg-type]


BAD_STATE_WARNINGS = (mujoco.mjtWarning.mjWARN_BADQPOS, mujoco.mjtWarning.mjWARN_BADQVEL,
                      mujoco.mjtWarning.mjWARN_BADQACC)
"""MuJoCo's warnings of a state it found bad and reset (autoreset); the rig checks the same."""


def physics_warned(d: mujoco.MjData) -> bool:
    """MuJoCo warned of a bad position, velocity or acceleration since `d` was reset."""
    return any(d.warning[w].number > 0 for w in BAD_STATE_WARNINGS)


def pinch_width_m(spec: ObjectSpec) -> float:
    """Width of the object across the pinch."""
    if spec.name == "paper_bowl":
        return 2 * 0.0015
    if spec.shape == "box":
        return 2 * spec.size_m[0]
    return 2 * spec.size_m[0]


@dataclass(frozen=True)
class PinchGeometry:
    """Tip-capsule end centres of the thumb (CMC at its limit) and index over their strokes,
    hand frame (m), to place precision-grasp objects where the two tips meet."""

    thumb: np.ndarray      # (N, 3)
    index: np.ndarray      # (N, 3)
    fractions: np.ndarray  # (N,)
    radii: float

    def center_for(self, width_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Centre and unit axis (thumb -> index) of the pinch: the stroke pair nearest half
        closure whose tips are the object's width plus their radii apart."""
        want = width_m + self.radii
        d = np.linalg.norm(self.thumb[:, None, :] - self.index[None, :, :], axis=-1)
        err = np.abs(d - want)
        f0 = layout.PINCH_STROKE_FRACTION
        cost = err / 0.002 + np.abs(self.fractions[:, None] - f0) + np.abs(
            self.fractions[None, :] - f0)
        cost[err > 0.003] = np.inf
        if not np.isfinite(cost).any():
            k = np.unravel_index(np.argmin(err), err.shape)
        else:
            k = np.unravel_index(np.argmin(cost), cost.shape)
        t, i = self.thumb[k[0]], self.index[k[1]]
        axis = (i - t) / max(float(np.linalg.norm(i - t)), 1e-9)
        # The object's centre sits between the pads: offset from the midpoint so each tip
        # is its radius plus half the width from it.
        rt = layout.FINGER_RADIUS_M["thumb"]
        center = t + axis * (rt + width_m / 2)
        return center, axis


def spec_bowl_wall_height(spec: ObjectSpec) -> float:
    """Height of the paper bowl's rim wall (scales with the bowl)."""
    return layout.BOWL_WALL_HEIGHT_M * spec.size_m[0] / 0.060


class GraspScene:
    """Model and data for one object; reset places a (randomized) copy of it."""

    def __init__(self, params: GloveParams, spec: ObjectSpec,
                 patient: PatientProfile | None = None, cfg: SimCfg | None = None,
                 rig: FirmwareRig | None = None) -> None:
        """rig: with firmware actuators, a firmware rig to share with other scenes (it is
        bound to this one at each `reset`); None: one of its own."""
        self.params = params
        self.spec = spec
        self.cfg = cfg or SimCfg()
        self.patient = patient or PatientProfile()
        self.model = compile_model(params, spec, self.patient, self.cfg)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.limits = limits_of(params)
        self.control_period_s = self.limits.control_period_s
        self.frame_skip = int(round(self.control_period_s / m.opt.timestep))
        self.stroke_max_m = np.array(self.limits.stroke_max_m)
        self._force_max = np.array(self.limits.force_max)
        self._release_rate = np.array(self.limits.release_speed)
        jn = [f"{d}_stroke" for d in DIGITS] + ["thumb_cmc"]
        self._qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in jn])
        self._vadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in jn])
        self._lift_q = m.jnt_qposadr[m.joint("wrist_lift").id]
        self._obj_q = m.jnt_qposadr[m.joint("object_free").id]
        self._obj_body = m.body("object").id
        self._hand_body = m.body("hand").id
        self._u_force = np.arange(N_ACTUATORS)
        self._u_pos = np.array([m.actuator(f"{a}_pos").id for a in ACTUATORS])
        self._u_abd = np.array([m.actuator(f"{d}_abd_pos").id for d in DIGITS])
        self._u_lift = m.actuator("lift").id
        self._abd_q = np.array([m.jnt_qposadr[m.joint(f"{d}_abd").id] for d in DIGITS])
        self._pos_kp = np.array([self.cfg.position_kp_n_per_m] * len(LINEAR)
                                + [self.cfg.cmc_position_kp_nm_per_rad])
        self.rig: FirmwareRig | None = None
        self._rig_state: RigState | None = None
        self._rig_joints = jn
        self._rig_fsrs = [f"{s}_fsr" for s in FINGERTIP_SENSORS]
        self._phase = 0
        """Physics steps since the last control boundary."""
        self.clamped = False
        """The firmware clamped the last command (a setpoint outside its range)."""
        if rig is not None and self.cfg.actuators != "firmware":
            raise ValueError(f"a shared firmware rig needs SimCfg.actuators 'firmware', got "
                             f"{self.cfg.actuators!r}")
        if self.cfg.actuators == "firmware":
            if rig is None:
                rig = FirmwareRig(m, self.data, jn, self._rig_fsrs, seed=self.cfg.glove_seed)
            else:
                rig.bind(m, self.data, jn, self._rig_fsrs)
            self.rig = rig
            rig.set_self_locking(self.cfg.drive == "self-locking")
            # The actuator model's reflected inertia is the joint's; its back-EMF replaces the
            # paper's actuator damping (1300 N/(m/s) there, about 1250 in the model).
            inertia, _ = self.rig.axis_constants()
            m.dof_armature[self._vadr] = inertia
            m.dof_damping[self._vadr] = 0.0
            mujoco.mj_setConst(m, self.data)
        # Geom classification for contact checks.
        code = np.zeros(m.ngeom, dtype=np.int8)
        for g in range(m.ngeom):
            name = m.body(m.geom_bodyid[g]).name
            for i, dg in enumerate(DIGITS):
                if name.startswith(f"{dg}_") and name != f"{dg}_base":
                    code[g] = 1 + i
        self._geom_code = code
        self._is_obj_geom = m.geom_bodyid == self._obj_body
        # Nominal object and support geometry, scaled per episode.
        self._obj_geoms = np.flatnonzero(self._is_obj_geom)
        self._nom_size = m.geom_size[self._obj_geoms].copy()
        self._nom_pos = m.geom_pos[self._obj_geoms].copy()
        self._nom_rbound = m.geom_rbound[self._obj_geoms].copy()
        self._nom_aabb = m.geom_aabb[self._obj_geoms].copy()
        self._nom_mass = float(m.body_mass[self._obj_body])
        self._nom_inertia = m.body_inertia[self._obj_body].copy()
        self._nom_ipos = m.body_ipos[self._obj_body].copy()
        self._support = {n: m.geom(n).id for n in
                         ["support_pedestal"] + [f"support_cradle{i}" for i in range(3)]
                         + [f"support_wall{i}" for i in range(4)]}
        # NOTE: geoms compiled at their body's frame are flagged "sameframe" and MuJoCo then
        # ignores geom_pos; the support's geoms are re-posed per episode, so clear the flag.
        m.geom_sameframe[list(self._support.values())] = 0
        self.pinch = self._pinch_geometry()
        # Per-episode variation (sim.suite): hand and object friction, finger stiffness.
        self._is_hand_geom = (m.body_rootid[m.geom_bodyid] == self._hand_body) & (
            m.geom_contype > 0)
        self._friction_geoms = np.flatnonzero(self._is_hand_geom | self._is_obj_geom)
        self._nom_friction = m.geom_friction[self._friction_geoms, 0].copy()
        self._finger_joints = np.array([
            j for j in range(m.njnt) if m.joint(j).name.rsplit("_", 1)[-1] in
            ("mcp", "pip", "dip", "ip") and m.joint(j).name.split("_")[0] in DIGITS])
        self._nom_stiffness = m.jnt_stiffness[self._finger_joints].copy()
        self.friction_scale = 1.0
        self.stiffness_scale = 1.0
        self.placement_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
        self.size_scale = 1.0
        self.mass_scale = 1.0
        self.lifted = False
        self.contact_time_s: float | None = None
        self._rel0 = np.zeros(3)
        self.obj_z0 = 0.0
        self._modes = np.full(N_ACTUATORS, Mode.FORCE, dtype=np.int8)
        self._force_mode = np.ones(N_ACTUATORS, dtype=bool)
        self._release_target = np.zeros(N_ACTUATORS)
        self._values = np.zeros(N_ACTUATORS)
        self.plant_ok = True
        """False once the physics blew up since reset: it went non-finite, or MuJoCo found a
        bad state and reset it on its own (the firmware rig then freezes the world). What
        the scene reads from then on is no grasp."""

    # --- episode set-up -----------------------------------------------------------------

    def _pinch_geometry(self, n: int = 24) -> PinchGeometry:
        m = self.model
        d = mujoco.MjData(m)
        fr = np.linspace(0.15, 0.95, n)
        out: dict[str, np.ndarray] = {}
        for dg in ("thumb", "index"):
            c = fit_coupling(self.params.digit(dg), self.params.joint_limits)
            names = ("mcp", "ip") if dg == "thumb" else ("mcp", "pip", "dip")
            pts = []
            for f in fr:
                ang = c.angles(np.array([f * c.stroke_max_m]))[0]
                vals = (ang[0], ang[2]) if dg == "thumb" else tuple(ang)
                for jn, v in zip(names, vals, strict=True):
                    d.joint(f"{dg}_{jn}").qpos = v
                d.joint("thumb_cmc").qpos = self.limits.position_max[ROTARY]
                mujoco.mj_kinematics(m, d)
                # The tip capsule's end centre: one radius back from the tip site.
                b = m.body(f"{dg}_distal").id
                end = (d.site(f"{dg}_tip").xpos
                       - d.xmat[b].reshape(3, 3)[:, 0] * layout.FINGER_RADIUS_M[dg])
                pts.append(HAND_ROT.T @ (end - d.xpos[self._hand_body]))
            out[dg] = np.array(pts)
        return PinchGeometry(out["thumb"], out["index"], fr,
                             layout.FINGER_RADIUS_M["thumb"] + layout.FINGER_RADIUS_M["index"])

    def reset(self, grasp: GraspType, size_scale: float = 1.0, mass_scale: float = 1.0,
              noise_seed: int = 0, keep_firmware: bool = False,
              variation: EpisodeVariation | None = None) -> None:
        """Place a (scaled) copy of the object for `grasp`; with firmware actuators the
        firmware boots and is armed, its sensor noise drawn from noise_seed, and is sent the
        grasp's modes.

        keep_firmware: the physics emulator's placement: the firmware keeps running (no boot,
        nothing sent: its host commands it over the link); the rig is bound to this scene.
        variation: the robust suite's placement offsets, friction and stiffness (`sim.suite`);
        None: the nominal episode."""
        if keep_firmware and self.rig is None:
            raise ValueError("keep_firmware needs firmware actuators (SimCfg.actuators "
                             "'firmware')")
        var = variation or EpisodeVariation()
        m, d = self.model, self.data
        mujoco.mj_resetData(m, d)
        self._scale_object(size_scale, mass_scale)
        self._set_friction_and_stiffness(var.friction_scale, var.stiffness_scale)
        spec = self.spec.scaled(size_scale, mass_scale)
        pl = placement(spec, self.pinch)
        d.qpos[self._abd_q] = np.clip(grasp.abduction_rad, m.jnt_range[
            [m.joint(f"{x}_abd").id for x in DIGITS], 0], m.jnt_range[
            [m.joint(f"{x}_abd").id for x in DIGITS], 1])
        d.ctrl[self._u_abd] = d.qpos[self._abd_q]
        # The first candidate offset that starts clear of the hand (the last is the spot).
        for k, offset in enumerate(var.placements):
            self._pose_object(spec, pl, offset)
            self._preshape_thumb()
            if k == len(var.placements) - 1 or self.object_clear_of_hand():
                self.placement_offset = offset
                break
        self.lifted = False
        self.contact_time_s = None
        self.plant_ok = True
        self._phase = 0
        self._release_target[:] = 0.0
        if self.rig is not None:
            mujoco.mj_forward(m, d)
            if keep_firmware:
                self.rig.bind(m, d, self._rig_joints, self._rig_fsrs)
                self.rig.set_self_locking(self.cfg.drive == "self-locking")
                self.rig.place(noise_seed)
            else:
                self.rig.boot(noise_seed)
                self.rig.open()
            self._rig_state = None
        if not keep_firmware:
            modes = [Mode(int(x)) for x in grasp.control]
            targets = [f * s for f, s in zip(grasp.hold_fraction, self.max_position(),
                                             strict=True)]
            self.command(modes, targets)
        mujoco.mj_forward(m, d)
        self.obj_z0 = float(d.xpos[self._obj_body, 2])
        self._rel0 = self._obj_rel()

    def _pose_object(self, spec: ObjectSpec, pl: Placement,
                     offset: tuple[float, float, float]) -> None:
        """Put the object (and its support) at `pl` moved by offset (dx, dy in the world's
        horizontal plane, m; yaw about world z, rad: about the object's centre, or for the
        bowl about its pinched rim)."""
        d = self.data
        dx, dy, yaw = offset
        hand_pos = np.array([0.0, 0.0, self.cfg.hand_height_m])
        center = hand_pos + HAND_ROT @ np.asarray(pl.center_hand_m)
        quat = np.asarray(pl.quat_world, dtype=float)
        if yaw:
            pivot = center
            if spec.name == "paper_bowl":
                pivot = hand_pos + HAND_ROT @ self.pinch.center_for(pinch_width_m(spec))[0]
            c, s = math.cos(yaw), math.sin(yaw)
            rz = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
            center = pivot + rz @ (center - pivot)
            turned = np.zeros(4)
            mujoco.mju_mulQuat(turned, np.array([math.cos(yaw / 2), 0.0, 0.0,
                                                 math.sin(yaw / 2)]), quat)
            quat = turned
        center = center + np.array([dx, dy, 0.0])
        self._place_support(spec, center, center[2] - spec.half_height_m)
        d.qpos[self._obj_q:self._obj_q + 3] = center
        d.qpos[self._obj_q + 3:self._obj_q + 7] = quat
        d.qpos[self._qadr] = self.model.qpos0[self._qadr]

    def object_clear_of_hand(self) -> bool:
        """Whether no hand geom interpenetrates the object as the scene stands (contacts
        recomputed)."""
        m, d = self.model, self.data
        mujoco.mj_forward(m, d)
        for c in d.contact[:d.ncon]:
            g1, g2 = int(c.geom[0]), int(c.geom[1])
            pair = (self._is_obj_geom[g1] and self._is_hand_geom[g2]) or (
                self._is_obj_geom[g2] and self._is_hand_geom[g1])
            if pair and c.dist < 0.0:
                return False
        return True

    def _set_friction_and_stiffness(self, friction_scale: float, stiffness_scale: float
                                    ) -> None:
        """Hand-object friction (both sides' sliding coefficient: MuJoCo takes the larger)
        and the patient's passive finger stiffness, × their nominal values."""
        for name, v in (("friction_scale", friction_scale),
                        ("stiffness_scale", stiffness_scale)):
            if not (math.isfinite(v) and v > 0):
                raise ValueError(f"{name} must be finite and > 0, got {v}")
        m = self.model
        m.geom_friction[self._friction_geoms, 0] = self._nom_friction * friction_scale
        m.jnt_stiffness[self._finger_joints] = self._nom_stiffness * stiffness_scale
        self.friction_scale, self.stiffness_scale = friction_scale, stiffness_scale

    def _preshape_thumb(self) -> None:
        """Turn the thumb CMC toward opposition as far as it goes without touching the object
        (the therapist's preshape), so closing starts from a natural opposed thumb."""
        m, d = self.model, self.data
        q = self._qadr[ROTARY]
        clear = layout.THUMB_PRESHAPE_CLEARANCE_M
        thumb = np.flatnonzero(self._geom_code == _CONTACT_THUMB)
        thumb = thumb[m.geom_contype[thumb] > 0]
        for ang in np.linspace(thumb_opposition_rad(), 0.0, 16):
            d.qpos[q] = ang
            mujoco.mj_kinematics(m, d)
            if all(mujoco.mj_geomDistance(m, d, int(a), int(b), clear, None) >= clear
                   for a in thumb for b in self._obj_geoms):
                return

    def max_position(self) -> np.ndarray:
        """Upper end of each actuator's position range (m strokes, rad CMC)."""
        return np.array(self.limits.position_max)

    def _scale_object(self, s: float, k: float) -> None:
        m, g = self.model, self._obj_geoms
        m.geom_size[g] = self._nom_size * s
        m.geom_pos[g] = self._nom_pos * s
        m.geom_rbound[g] = self._nom_rbound * s
        m.geom_aabb[g] = self._nom_aabb * s
        b = self._obj_body
        m.body_mass[b] = self._nom_mass * k
        m.body_inertia[b] = self._nom_inertia * k * s * s
        m.body_ipos[b] = self._nom_ipos * s
        self.size_scale, self.mass_scale = s, k

    def _place_support(self, spec: ObjectSpec, center: np.ndarray, bottom: float) -> None:
        m = self.model
        hide = np.array([0.0, 0.0, -1.0])
        for gid in self._support.values():
            m.geom_pos[gid] = hide
            m.geom_size[gid] = (0.001, 0.001, 0.001)
        foot = 0.9 * spec.size_m[0]
        if spec.shape == "box":
            fx, fy = 0.8 * spec.size_m[0], 0.8 * spec.size_m[1]
        else:
            fx = fy = foot
        top = bottom
        if spec.shape == "sphere":
            # A three-ball cradle on the pedestal keeps the ball from rolling.
            r, rc = spec.size_m[0], 0.006
            ring = 0.45 * r
            top = center[2] - math.sqrt((r + rc) ** 2 - ring**2) - rc
            for i in range(3):
                a = 2 * math.pi * i / 3
                gid = self._support[f"support_cradle{i}"]
                m.geom_pos[gid] = (center[0] + ring * math.cos(a), center[1] + ring * math.sin(a),
                                   top + rc)
                m.geom_size[gid] = (rc, 0, 0)
        if spec.name == "pen":
            # A low-friction holder tube of four walls keeps the pen upright.
            r, h, t = spec.size_m[0], 0.025, 0.002
            for i, (dx, dy) in enumerate(((1, 0), (-1, 0), (0, 1), (0, -1))):
                gid = self._support[f"support_wall{i}"]
                off = r + t + 0.0005
                m.geom_pos[gid] = (center[0] + dx * off, center[1] + dy * off, bottom + h / 2)
                m.geom_size[gid] = (t if dx else r + 2 * t, t if dy else r + 2 * t, h / 2)
            fx = fy = r + 3 * t
        gid = self._support["support_pedestal"]
        m.geom_pos[gid] = (center[0], center[1], top / 2)
        m.geom_size[gid] = (fx, fy, top / 2)
        # Bounding volumes for the broad phase.
        for gid in self._support.values():
            size = m.geom_size[gid]
            if m.geom_type[gid] == mujoco.mjtGeom.mjGEOM_SPHERE:
                m.geom_rbound[gid] = size[0]
                m.geom_aabb[gid] = (0, 0, 0, size[0], size[0], size[0])
            else:
                m.geom_rbound[gid] = float(np.linalg.norm(size))
                m.geom_aabb[gid] = (0, 0, 0, *size)

    # --- commands -----------------------------------------------------------------------

    def command(self, modes: list[Mode], values: list[float] | np.ndarray) -> None:
        """Per-actuator mode and setpoint (N / N·m for FORCE, m / rad for POSITION)."""
        m, d = self.model, self.data
        fmax = self._force_max
        vals = np.asarray(values, dtype=float)
        self._values = vals.copy()
        if self.rig is not None:
            self._modes[:] = [int(x) for x in modes]
            self._force_mode = self._modes == Mode.FORCE
            self._send()
            return
        for i, mode in enumerate(modes):
            u = self._u_pos[i]
            if mode == Mode.FORCE:
                d.ctrl[i] = float(np.clip(vals[i], 0.0, fmax[i]))
                kp = 0.0
            elif mode == Mode.POSITION:
                d.ctrl[i] = 0.0
                d.ctrl[u] = float(np.clip(vals[i], *m.actuator_ctrlrange[u]))
                kp = self._pos_kp[i]
            elif mode == Mode.RELEASE:
                d.ctrl[i] = 0.0
                if self._modes[i] != Mode.RELEASE:
                    self._release_target[i] = float(d.qpos[self._qadr[i]])
                d.ctrl[u] = self._release_target[i]
                kp = self._pos_kp[i]
            else:
                d.ctrl[i] = 0.0
                kp = 0.0
            if m.actuator_gainprm[u, 0] != kp:
                m.actuator_gainprm[u, 0] = kp
                m.actuator_biasprm[u, 1] = -kp
            self._modes[i] = mode
        self._force_mode = self._modes == Mode.FORCE

    def set_forces(self, forces: np.ndarray) -> None:
        """Fast path for the environment: motor setpoints of the force-controlled actuators
        (others get 0; MuJoCo clamps each to its 0-13 N / 0-0.35 N·m ctrlrange)."""
        self._values = np.where(self._force_mode, forces, self._values)
        if self.rig is not None:
            self._send()
            return
        self.data.ctrl[:N_ACTUATORS] = np.where(self._force_mode, forces, 0.0)

    def commanded(self) -> tuple[np.ndarray, np.ndarray]:
        """The modes and setpoints last commanded (before any clamping)."""
        return self._modes.copy(), self._values.copy()

    def _send(self) -> None:
        assert self.rig is not None
        ack = self.rig.command(self._modes, self._values)
        self.clamped = ack is not None and ack.name == "CLAMPED"
        self._rig_state = None

    # --- stepping -----------------------------------------------------------------------

    def step(self) -> None:
        """Advance one control period (from a control boundary to the next)."""
        m, d = self.model, self.data
        if self.rig is not None:
            self.advance(self.frame_skip - self._phase)
            return
        if np.any(self._modes == Mode.RELEASE):
            self._step_release()
        else:
            mujoco.mj_step(m, d, nstep=self.frame_skip)
        self.plant_ok = self.plant_ok and not physics_warned(d)
        self._control_boundary()

    def advance(self, n_steps: int, on_boundary: Callable[[], None] | None = None) -> int:
        """n physics steps with the firmware in the loop (firmware actuators only), in pieces
        that end at each control boundary (every `frame_skip` steps since reset), where the
        lift starts and then `on_boundary` runs. Returns how many boundaries it crossed."""
        if self.rig is None:
            raise RuntimeError("advance needs firmware actuators; ideal ones step() whole "
                               "control periods")
        if n_steps < 0:
            raise ValueError(f"n_steps must be >= 0, got {n_steps}")
        crossed = 0
        while n_steps > 0:
            k = min(n_steps, self.frame_skip - self._phase)
            self.plant_ok = self.rig.step(k) and self.plant_ok
            self._rig_state = None
            self._phase += k
            n_steps -= k
            if self._phase == self.frame_skip:
                self._phase = 0
                crossed += 1
                self._control_boundary()
                if on_boundary is not None:
                    on_boundary()
        return crossed

    def _control_boundary(self) -> None:
        """At each control boundary: the lift starts once thumb and index touch the object,
        then ramps to its force."""
        d = self.data
        if self.lifted:
            ramp = 1.0 if self.cfg.lift_ramp_s <= 0 else min(
                1.0, (d.time - self.contact_time_s) / self.cfg.lift_ramp_s)
            d.ctrl[self._u_lift] = ramp * self.cfg.lift_force_n
        elif self._thumb_and_index_touch():
            self.lifted = True
            self.contact_time_s = float(d.time)
            self._rel0 = self._obj_rel()

    def _step_release(self) -> None:
        m, d = self.model, self.data
        chunks = 10
        n = self.frame_skip // chunks
        dt = n * m.opt.timestep
        rate = self._release_rate
        idx = np.flatnonzero(self._modes == Mode.RELEASE)
        lo = self.model.actuator_ctrlrange[self._u_pos, 0]
        for _ in range(chunks):
            self._release_target[idx] = np.maximum(lo[idx], self._release_target[idx]
                                                   - rate[idx] * dt)
            d.ctrl[self._u_pos[idx]] = self._release_target[idx]
            mujoco.mj_step(m, d, nstep=n)

    def digits_touching(self) -> np.ndarray:
        """(5,) bool: which digits (thumb..little) touch the object now."""
        d = self.data
        out = np.zeros(len(DIGITS) + 1, dtype=bool)
        if d.ncon:
            g = d.contact.geom[:d.ncon]
            obj = self._is_obj_geom[g]
            codes = self._geom_code[g[obj[:, 0] | obj[:, 1]]].ravel()
            out[codes] = True
        return out[1:]

    def touching_thumb_and_index(self) -> bool:
        t = self.digits_touching()
        return bool(t[0] and t[1])

    def _thumb_and_index_touch(self) -> bool:
        return self.touching_thumb_and_index()

    # --- measurements -------------------------------------------------------------------

    def _obj_rel(self) -> np.ndarray:
        d = self.data
        return d.xpos[self._obj_body] - d.xpos[self._hand_body]

    def firmware_state(self) -> RigState:
        """The firmware's measurements now (firmware actuators only)."""
        if self.rig is None:
            raise RuntimeError("this scene has ideal actuators: there is no firmware")
        if self._rig_state is None:
            self._rig_state = self.rig.state()
        return self._rig_state

    def positions(self) -> np.ndarray:
        """Stroke (m) and CMC angle (rad): the encoders (firmware) or the joints (ideal)."""
        if self.rig is not None:
            return self.firmware_state().position
        return self.data.qpos[self._qadr]

    def speeds(self) -> np.ndarray:
        if self.rig is not None:
            return self.firmware_state().speed
        return self.data.qvel[self._vadr]

    def forces(self) -> np.ndarray:
        """Force (N) or torque (N·m) of each actuator as measured: the firmware's estimate
        from filtered current, or (ideal) what its motor plus its position loop applies."""
        if self.rig is not None:
            return self.firmware_state().force
        f = self.data.actuator_force
        return f[self._u_force] + f[self._u_pos]

    def applied_forces(self) -> np.ndarray:
        """What each actuator really puts on its joint (the physics' truth)."""
        if self.rig is not None:
            return self.firmware_state().motor_force
        return self.forces()

    def fingertip_forces(self) -> np.ndarray:
        """Thumb and index fingertip force (N): the firmware's FSR estimate, or (ideal) the
        contact force on the pad."""
        if self.rig is not None:
            return self.firmware_state().fsr_n
        return self.data.sensordata[:len(FINGERTIP_SENSORS)]

    def true_positions(self) -> np.ndarray:
        """The joints' strokes and CMC angle (for drawing the hand as it is)."""
        return self.data.qpos[self._qadr]

    def slip_m(self) -> float:
        """Object displacement relative to the hand since thumb and index first touched it."""
        if not self.lifted:
            return 0.0
        return float(np.linalg.norm(self._obj_rel() - self._rel0))

    def vertical_slip_m(self) -> float:
        """|Δh_e - Δh_o| since contact: hand rise minus object rise (Eq. 21). This is the
        slip the environment terminates and scores on; horizontal settling of the object
        in the closing hand is not slip."""
        if not self.lifted:
            return 0.0
        return float(abs(self._obj_rel()[2] - self._rel0[2]))

    def object_raise_m(self) -> float:
        return float(self.data.xpos[self._obj_body, 2] - self.obj_z0)

    def hand_raise_m(self) -> float:
        return float(self.data.qpos[self._lift_q])

