"""The rigid spider's MJCF for one config, and what is looked up in it by name.

``xmls/spider.xml`` (its header documents sizes, masses, joints and motors) is loaded unchanged unless the config's
morphology, ``Conditions`` or model levers change it (``changed_spec``): the morphology settings reshape the robot
(``reshaped``: hip ranges, motors, segment lengths, the body's mass); lost legs lose their motors' force, and amputated ones
their mass and contacts; ``foot_tips='sphere'`` gives each tarsus one contact sphere at its tip; ``whole_legs_collide``
lets every leg capsule touch the ground; terrain adds a tilted floor, boxes or a height field. ``Layout`` holds the
sensor addresses and indices the terms and simulators read, and the start (``start_qpos``: the ``home`` keyframe in
the config's start pose, heading and raise, set on the ground under it). Names are looked up, never indices.
"""

from __future__ import annotations

import math

import mujoco
import numpy as np

from spider_mjx import terrain
from spider_mjx.models.contract import yaw_quaternion
from spider_mjx.models.rigid.config import (CONES, INTEGRATORS, LEG_SEGMENTS, LEGS, MOTOR_NAMES, ROOT_BODY,
                                            SEGMENT_ANGLES_DEG, WINDUP_RANGE_RAD, XML_PATH, RigidConfig)

AMPUTATED_MASS_KG = 1e-6
"""Mass of each capsule of an amputated leg: MuJoCo needs a moving body to have some (its joints keep the motor
armature, so nothing divides by zero); 1 mg in a spider of about 1 kg."""
STEP_HALF_WIDTH_M = 5.0

FLOOR_CONTACTS = {mujoco.mjtGeom.mjGEOM_SPHERE: 1, mujoco.mjtGeom.mjGEOM_CAPSULE: 2}
"""Most contacts MuJoCo generates between the floor plane and one geom, by geom type."""


def reshaped(spec: mujoco.MjSpec, config: RigidConfig) -> None:
    """Give the MJCF the config's morphology: hip ranges (the joints' and the set points'), motor torque and speed,
    segment lengths (each segment at its angle, its mass in proportion to its length, the foot site at the tarsus's
    end, the home pose as high above the ground as the MJCF's) and the cephalothorax's mass."""
    yaw, pitch = config.hip_limits_rad
    for leg in LEGS.names:
        for axis, limit in (("yaw", yaw), ("pitch", pitch)):
            spec.joint(f"{leg}_hip_{axis}").range = [-math.degrees(limit), math.degrees(limit)]  # compiler: degrees
            actuator = spec.actuator(f"{leg}_{axis}")
            actuator.actrange = [-limit, limit]  # radians: MuJoCo converts no actuator range
            actuator.forcerange = [-config.motor_torque_n_m, config.motor_torque_n_m]
            actuator.ctrlrange = [-config.motor_speed_rad_s, config.motor_speed_rad_s]
    home = spec.key("home")
    foot = spec.site(f"{LEGS.names[0]}_foot")
    radius = spec.geom(f"{LEGS.names[0]}_tarsus").size[0]
    clearance = home.qpos[2] - (-foot.pos[2]) - radius  # how far the MJCF's home pose holds the feet off the ground
    lengths = {"femur": config.femur_m, "tibia": config.tibia_m, "tarsus": config.tarsus_m}
    for leg in LEGS.names:
        end = np.zeros(3)
        for segment in LEG_SEGMENTS:
            geom = spec.geom(f"{leg}_{segment}")
            angle = math.radians(SEGMENT_ANGLES_DEG[segment])
            start, end = end, end + lengths[segment] * np.array([math.cos(angle), 0.0, math.sin(angle)])
            geom.fromto = [*start, *end]
            geom.mass = geom.mass * lengths[segment] / getattr(RigidConfig, f"{segment}_m")
        spec.site(f"{leg}_foot").pos = end
    qpos = np.array(home.qpos)
    qpos[2] = -spec.site(f"{LEGS.names[0]}_foot").pos[2] + radius + clearance
    home.qpos = qpos
    spec.body(ROOT_BODY).pos = [0.0, 0.0, qpos[2]]
    spec.geom(ROOT_BODY).mass = config.body_mass_kg


def changed_spec(config: RigidConfig) -> mujoco.MjSpec:
    """The MJCF with the config's morphology, lost legs, sphere foot tips, whole-leg contacts and terrain applied."""
    spec = mujoco.MjSpec.from_file(str(XML_PATH))
    if config.morphology:
        reshaped(spec, config)
    for leg in config.disabled_legs:
        for axis in ("yaw", "pitch"):  # no force: the servo's gain and its bias are zero
            actuator = spec.actuator(f"{leg}_{axis}")
            actuator.gainprm[0] = 0.0
            actuator.biasprm[1] = actuator.biasprm[2] = 0.0
        if config.leg_loss == "amputated":
            for segment in LEG_SEGMENTS:
                geom = spec.geom(f"{leg}_{segment}")
                geom.mass, geom.contype, geom.conaffinity = AMPUTATED_MASS_KG, 0, 0
    if config.foot_tips == "sphere":
        for leg, present in zip(LEGS.names, config.leg_present):
            tarsus = spec.geom(f"{leg}_tarsus")
            spec.body(f"{leg}_leg").add_geom(
                name=f"{leg}_tip", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[tarsus.size[0], 0, 0],
                pos=spec.site(f"{leg}_foot").pos, mass=0.0, contype=0, conaffinity=int(present),
                condim=tarsus.condim, friction=tarsus.friction, rgba=tarsus.rgba)
            tarsus.conaffinity = 0
    if config.whole_legs_collide:
        for leg, present in zip(LEGS.names, config.leg_present):
            if not present:
                continue
            for segment in LEG_SEGMENTS[:-1]:
                spec.geom(f"{leg}_{segment}").conaffinity = 1
    ground = config.ground
    floor = spec.geom("floor")
    if ground.kind == "slope":
        half = math.radians(-ground.slope_deg) / 2  # a plane rising along +x: turned about +y by -DEG
        floor.quat = [math.cos(half), 0.0, math.sin(half), 0.0]
    elif ground.kind == "steps":
        for k in range(terrain.STEP_COUNT):
            start = terrain.STEP_START_M + k * terrain.STEP_TREAD_M
            end = terrain.STEP_START_M + terrain.STEP_COUNT * terrain.STEP_TREAD_M + 1.0
            spec.worldbody.add_geom(
                name=f"step{k}", type=mujoco.mjtGeom.mjGEOM_BOX, contype=1, conaffinity=0, rgba=floor.rgba,
                size=[(end - start) / 2, STEP_HALF_WIDTH_M, ground.step_height_m / 2],
                pos=[(start + end) / 2, 0.0, (k + 0.5) * ground.step_height_m])
    elif ground.kind == "rough":
        x, y = terrain.grid()
        height = ground.height(x, y)
        low, high = float(height.min()), float(height.max())
        x0, x1, y0, y1 = terrain.ROUGH_EXTENT_M
        spec.add_hfield(name="rough", nrow=x.shape[0], ncol=x.shape[1],
                        size=[(x1 - x0) / 2, (y1 - y0) / 2, high - low, 0.05],
                        userdata=((height - low) / (high - low)).astype(np.float32).ravel().tolist())
        spec.worldbody.add_geom(name="rough_ground", type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname="rough",
                                contype=1, conaffinity=0, rgba=floor.rgba,
                                pos=[(x0 + x1) / 2, (y0 + y1) / 2, low])
        floor.pos = [0.0, 0.0, low - 0.05]  # beyond the height field's edge, the ground is its base
    return spec


def load_mj_model(config: RigidConfig) -> mujoco.MjModel:
    changed = (config.disabled_legs or config.whole_legs_collide or not config.ground.flat
               or config.foot_tips != RigidConfig.foot_tips or config.morphology)
    model = changed_spec(config).compile() if changed else mujoco.MjModel.from_xml_path(str(XML_PATH))
    if config.cone is not None:
        model.opt.cone = CONES[config.cone]
    if config.integrator is not None:
        model.opt.integrator = INTEGRATORS[config.integrator]
    if config.timestep_s is not None:
        model.opt.timestep = config.timestep_s
    if config.solver_iterations is not None:
        model.opt.iterations = config.solver_iterations
    if config.line_search_iterations is not None:
        model.opt.ls_iterations = config.line_search_iterations
    if config.windup:
        model.actuator_actrange[:] = (-WINDUP_RANGE_RAD, WINDUP_RANGE_RAD)
    return model


def strided(addresses):
    """Sensor addresses as a slice where they are evenly spaced (a view, not a gathered copy), else an index array."""
    addresses = np.asarray(addresses)
    steps = np.diff(addresses)
    if steps.size and steps[0] > 0 and np.all(steps == steps[0]):
        return slice(int(addresses[0]), int(addresses[-1]) + 1, int(steps[0]))
    return addresses


class Layout:
    """Sensor slices and other indices, looked up by name once per model, and the start and ground of its config."""

    def __init__(self, model: mujoco.MjModel, config: RigidConfig):
        def sensor(name):
            s = model.sensor(name)
            return slice(int(s.adr[0]), int(s.adr[0]) + int(s.dim[0]))

        self.body_pos = sensor("body_pos")
        self.body_quat = sensor("body_quat")
        self.foot_z = strided([sensor(f"{leg}_foot_pos").start + 2 for leg in LEGS.names])
        self.ground = config.ground
        self.foot_xy = None if self.ground.flat else tuple(
            strided([sensor(f"{leg}_foot_pos").start + i for leg in LEGS.names]) for i in range(2))
        """The sensor addresses of the feet's x and of their y, read only on terrain other than flat."""
        self.present = config.leg_present
        self.torque = strided([sensor(f"{m}_torque").start for m in MOTOR_NAMES])
        self.rate = strided([sensor(f"{m}_rate").start for m in MOTOR_NAMES])
        self.actuators = np.array([model.actuator(m).id for m in MOTOR_NAMES])
        self.motor_of_actuator = np.argsort(self.actuators)
        foot_geom = model.geom(f"{LEGS.names[0]}_tarsus")
        self.foot_radius = float(foot_geom.size[0])
        body_geom = model.geom(ROOT_BODY)
        self.body_radius = float(body_geom.size[0])
        self.home_qpos = np.array(model.key("home").qpos, np.float64)
        self.ctrl_low = model.actuator_ctrlrange[self.actuators, 0].astype(np.float32)
        self.ctrl_high = model.actuator_ctrlrange[self.actuators, 1].astype(np.float32)
        self.start = start_qpos(model, self, config)



def capsule_ends(m: mujoco.MjModel, d: mujoco.MjData, geom: int) -> tuple[np.ndarray, np.ndarray]:
    """The two ends of a capsule's axis in world coordinates (after ``mj_kinematics``), as its MJCF fromto runs
    (MuJoCo points a fromto capsule's z axis from its second point to its first)."""
    axis = d.geom_xmat[geom].reshape(3, 3)[:, 2] * m.geom_size[geom, 1]
    return d.geom_xpos[geom] + axis, d.geom_xpos[geom] - axis



POSE_QUATERNIONS = {"upright": (1.0, 0.0, 0.0, 0.0), "upside-down": (0.0, 1.0, 0.0, 0.0),
                    "on-side": (math.sqrt(0.5), math.sqrt(0.5), 0.0, 0.0)}
"""w, x, y, z of each start pose before the heading: upside down is turned half a turn about the forward axis, on
its side a quarter turn, left side up."""


def pose_quaternion(cfg: RigidConfig) -> np.ndarray:
    """The start pose's orientation (``random``: uniform over rotations, drawn from ``start_pose_seed``)."""
    if cfg.start_pose == "random":
        q = np.random.default_rng(cfg.start_pose_seed).normal(size=4)
        return q / np.linalg.norm(q)
    return np.asarray(POSE_QUATERNIONS[cfg.start_pose], np.float64)


def ground_clearance(m: mujoco.MjModel, qpos: np.ndarray, ground: terrain.Terrain) -> float:
    """Least height (m) of any geom that touches the ground above the ground under it, at ``qpos``."""
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_kinematics(m, d)
    floor = m.geom("floor").id
    lowest = []
    for g in range(m.ngeom):
        if g == floor or not m.geom_conaffinity[g] or int(m.geom_type[g]) not in map(int, FLOOR_CONTACTS):
            continue
        radius = m.geom_size[g, 0]
        ends = [d.geom_xpos[g]] if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE else capsule_ends(m, d, g)
        lowest += [p[2] - radius - float(ground.height(np.float64(p[0]), np.float64(p[1]))) for p in ends]
    return min(lowest)


def start_qpos(m: mujoco.MjModel, layout: Layout, cfg: RigidConfig) -> np.ndarray:
    """The ``home`` keyframe's qpos in the start pose, turned by ``start_heading_rad`` about the vertical and raised
    by ``start_raise_m``. In another pose or on terrain other than flat it is first lifted or lowered until it
    clears the ground under it by as much as the home pose clears flat ground."""
    qpos = layout.home_qpos.copy()
    posed = np.zeros(4)
    mujoco.mju_mulQuat(posed, pose_quaternion(cfg), qpos[3:7])
    turn = np.zeros(4)
    mujoco.mju_mulQuat(turn, yaw_quaternion(cfg.start_heading_rad), posed)
    if cfg.start_pose != "upright" or not cfg.ground.flat:
        home = layout.home_qpos.copy()
        flat = ground_clearance(m, home, terrain.Terrain())
        qpos[3:7] = turn
        qpos[2] += flat - ground_clearance(m, qpos, cfg.ground)
    qpos[2] += cfg.start_raise_m
    qpos[3:7] = turn
    return qpos



def warp_capacity(mj_model: mujoco.MjModel) -> tuple[int, int]:
    """(contacts, constraint rows) one candidate can need: MuJoCo Warp allocates them up front."""
    floor = mj_model.geom("floor")
    touching = [g for g in range(mj_model.ngeom) if g != floor.id
                and (mj_model.geom_contype[g] & floor.conaffinity[0] or floor.contype[0] & mj_model.geom_conaffinity[g])]
    kinds = {int(mj_model.geom_type[g]) for g in touching} - set(FLOOR_CONTACTS)
    if kinds:
        raise ValueError(f"mjx_impl='warp' sizes contacts for spheres and capsules on the floor only, not geom types {kinds}.")
    contacts = sum(FLOOR_CONTACTS[int(mj_model.geom_type[g])] for g in touching)
    condim = int(mj_model.geom_condim[touching].max())
    rows_per_contact = condim if mj_model.opt.cone == mujoco.mjtCone.mjCONE_ELLIPTIC else 2 * (condim - 1)
    return contacts, contacts * rows_per_contact + int(np.sum(mj_model.jnt_limited))

