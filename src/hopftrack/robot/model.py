"""Everything the rest of hopftrack needs to know about a robot, in one place.

A :class:`Robot` wraps a compiled MuJoCo model of a 12-joint quadruped and knows

* the canonical joint order ``FR, FL, RR, RL`` x ``hip (ab/ad), thigh, calf``;
* the nominal (standing) pose, the link length ``l`` and the nominal thigh angle ``theta0``
  that enter the reference speed ``v_ref = 4 l cos(theta0) sin(A_h) / (beta T)``;
* the signs that turn the TG's signals into joint angles (``thigh_sign``, ``knee_sign``);
* the left/right index and sign maps from which every mirror map is derived
  (``leg_mirror``, ``joint_mirror``, ``joint_mirror_sign``);
* where each joint lives in ``qpos``/``qvel``/``ctrl`` and where each sensor lives in
  ``sensordata``.

Sensors are added here with ``mujoco.MjSpec``, the same way for our own Go1 and for any other
quadruped MJCF loaded by path, so that the environment never depends on what a file ships:

================  ===  =======================================================
sensor            dim  meaning
================  ===  =======================================================
base_linvel        3   trunk linear velocity in the trunk frame (velocimeter; the env uses the end-of-step qvel)
foot_contact       4   1 if the leg's calf body (foot) touches the floor
body_contact       9   1 if trunk, a hip or a thigh body touches the floor
torque            12   actuator force = joint torque (gear 1), canonical order
accelerometer      3   specific force at the trunk origin, trunk frame (``robot_sensors=True`` only)
foot_force        12   net contact force on each calf body (foot), world frame (``robot_sensors=True`` only)
================  ===  =======================================================

The last two are what a Go1's IMU and foot sensors measure (the env's sensor model,
``hopftrack.env.sensors``, adds their noise); they are added only when asked for, so that a
model without them steps exactly as before.
"""

from __future__ import annotations

import dataclasses
import os
from importlib import resources

import mujoco
import numpy as np

from hopftrack.errors import UsageError

LEGS = ("FR", "FL", "RR", "RL")
JOINTS_PER_LEG = ("hip", "thigh", "calf")
JOINT_NAMES = tuple(f"{leg}_{j}" for leg in LEGS for j in JOINTS_PER_LEG)
#: Canonical indices of the four hip ab/ad joints.
ABAD_JOINTS = tuple(i for i, name in enumerate(JOINT_NAMES) if name.endswith("_hip"))
#: Canonical indices of the four thigh joints, and which legs are on the left (+y) side.
THIGH_JOINTS = tuple(i for i, name in enumerate(JOINT_NAMES) if name.endswith("_thigh"))
#: Canonical indices of the four knee (calf) joints.
KNEE_JOINTS = tuple(i for i, name in enumerate(JOINT_NAMES) if name.endswith("_calf"))
#: The bodies of the ``body_contact`` sensor block, in its order.
CONTACT_BODIES = ("trunk",) + tuple(f"{leg}_{p}" for leg in LEGS for p in ("hip", "thigh"))
LEFT_LEGS = tuple(leg[1] == "L" for leg in LEGS)
#: Which legs are at the front.
FRONT_LEGS = tuple(leg[0] == "F" for leg in LEGS)

#: Default gains of our Go1 servos (N m / rad, N m s / rad); docs/robot.md says why.
DEFAULT_KP = 100.0
DEFAULT_KD = 2.5
#: Physics: MuJoCo timestep (s) and substeps per 100 Hz control step; docs/robot.md measures it.
DEFAULT_TIMESTEP = 0.005
CONTROL_DT = 0.01
#: The rest of our physics settings, applied to any MJCF by ``load_robot`` (and what go1.xml holds):
#: integrator, reflected rotor inertia (armature, kg m^2) and joint damping (N m s / rad) per joint.
INTEGRATOR = mujoco.mjtIntegrator.mjINT_IMPLICITFAST
ARMATURE = {"hip": 0.00403, "thigh": 0.00403, "calf": 0.00906}
JOINT_DAMPING = 0.05


class RobotError(UsageError):
    """A robot file or joint map that cannot be used (the CLI reports it in one line)."""


def _mirror_leg_name(leg: str) -> str:
    return leg[0] + {"R": "L", "L": "R"}[leg[1]]


@dataclasses.dataclass(frozen=True)
class Robot:
    model: mujoco.MjModel
    nominal: np.ndarray  # (12,) joint angles of the standing pose, canonical order
    link_length: float  # l: thigh length = calf length (m)
    theta0: float  # nominal thigh angle (rad); the knee's nominal angle is -2 theta0
    thigh_sign: float  # joint offset = thigh_sign * TG x (stance sweeps the foot backward)
    knee_sign: float  # joint offset = knee_sign * TG knee lift (flexes the knee)
    kp: float
    kd: float
    substeps: int
    qpos_adr: np.ndarray  # (12,) into qpos
    qvel_adr: np.ndarray  # (12,) into qvel
    actuator: np.ndarray  # (12,) actuator index of each canonical joint
    sensor: dict  # name -> slice into sensordata
    trunk_body: int
    home_qpos: np.ndarray  # (nq,) standing state
    standing_height: float
    changes: tuple[str, ...] = ()  # what load_robot changed in the file to apply our physics settings
    ground_geoms: tuple[int, ...] = ()  # the ground's geoms: the floor plane, or the terrain's heightfield and boxes

    @property
    def ground_geom(self) -> int:
        """The ground's first geom: the floor plane, or the terrain's heightfield."""
        return self.ground_geoms[0]

    # ---- mirror maps (left <-> right), the only place they are defined -------------------
    @property
    def leg_mirror(self) -> np.ndarray:
        """Index map over LEGS: leg i of the mirrored robot is leg ``leg_mirror[i]``."""
        return np.array([LEGS.index(_mirror_leg_name(leg)) for leg in LEGS])

    @property
    def joint_mirror(self) -> np.ndarray:
        """Index map over the 12 canonical joints (legs swapped left/right)."""
        lm = self.leg_mirror
        return np.array([3 * lm[i // 3] + i % 3 for i in range(12)])

    @property
    def joint_mirror_sign(self) -> np.ndarray:
        """Sign of each canonical joint under mirroring: ab/ad negated, thigh and calf kept."""
        return np.tile(np.array([-1.0, 1.0, 1.0]), 4)

    def mirror_joints(self, q: np.ndarray) -> np.ndarray:
        """psi on joint-space arrays (..., 12): swap legs, negate ab/ad."""
        return q[..., self.joint_mirror] * self.joint_mirror_sign

    @property
    def timestep(self) -> float:
        return float(self.model.opt.timestep)

    def nominal_joint_range(self) -> tuple[np.ndarray, np.ndarray]:
        lo = self.model.jnt_range[self._joint_ids, 0]
        hi = self.model.jnt_range[self._joint_ids, 1]
        return lo.copy(), hi.copy()

    @property
    def _joint_ids(self) -> np.ndarray:
        return np.array(
            [np.flatnonzero(self.model.jnt_qposadr == a)[0] for a in self.qpos_adr]
        )

    def leg_chain(self) -> dict:
        """The legs as kinematic chains, for the controller's leg kinematics
        (:mod:`hopftrack.control.kinematics`): per leg (FR, FL, RR, RL) and joint (ab/ad, thigh,
        knee) the joint's body position in its parent's frame (m), that body's rotation (3 x 3),
        the joint's anchor in the body (m) and its axis; the foot sphere's centre in the calf frame
        and its radius (m). Plain lists (JSON). RobotError if a leg is not a chain of three bodies
        hanging from the trunk, ending in a sphere foot."""
        m = self.model
        out = {"body_pos": [], "body_rot": [], "joint_pos": [], "axis": [], "foot_pos": [], "foot_radius": []}
        for leg, joints in zip(LEGS, self._joint_ids.reshape(4, 3)):
            hip, thigh, calf = m.jnt_bodyid[joints]
            if [m.body_parentid[hip], m.body_parentid[thigh], m.body_parentid[calf]] != [self.trunk_body, hip, thigh]:
                raise RobotError(f"the {leg} leg is not a chain trunk -> hip -> thigh -> calf body; "
                                 "the state estimator needs one")
            feet = [g for g in range(m.ngeom) if m.geom_bodyid[g] == calf and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE]
            if not feet:
                raise RobotError(f"the {leg} calf has no sphere foot; the state estimator needs one")
            rot = np.zeros(9)
            out["body_pos"].append([m.body_pos[b].tolist() for b in (hip, thigh, calf)])
            out["body_rot"].append([(mujoco.mju_quat2Mat(rot, m.body_quat[b]), rot.reshape(3, 3).tolist())[1]
                                    for b in (hip, thigh, calf)])
            out["joint_pos"].append([m.jnt_pos[j].tolist() for j in joints])
            out["axis"].append([m.jnt_axis[j].tolist() for j in joints])
            out["foot_pos"].append(m.geom_pos[feet[0]].tolist())
            out["foot_radius"].append(float(m.geom_size[feet[0], 0]))
        return out

    def torque_limit(self) -> np.ndarray:
        return self.model.actuator_forcerange[self.actuator, 1].copy()

    @property
    def track_width(self) -> float:
        """Lateral distance (m) between the left and the right feet in the standing pose (the mean
        of each side's calf-body origins, or of their sphere feet where the file has them)."""
        data = mujoco.MjData(self.model)
        data.qpos[:] = self.home_qpos
        mujoco.mj_kinematics(self.model, data)
        calf = self.model.jnt_bodyid[self._joint_ids[[3 * leg + 2 for leg in range(4)]]]
        y = []
        for b in calf:
            feet = [g for g in range(self.model.ngeom)
                    if self.model.geom_bodyid[g] == b and self.model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE]
            y.append(float(np.mean(data.geom_xpos[feet, 1])) if feet else float(data.xpos[b, 1]))
        y = np.array(y) - float(data.xpos[self.trunk_body, 1])
        left = np.array(LEFT_LEGS)
        return float(y[left].mean() - y[~left].mean())


def default_xml() -> str:
    return str(resources.files("hopftrack.robot").joinpath("go1.xml"))


TERRAIN_GEOM = "hopftrack_terrain"


def _add_ground(spec: mujoco.MjSpec, terrain) -> tuple[str, list[str]]:
    """The ground: (the geom the contact sensors read, the names of every ground geom). Without
    ``terrain``: the file's floor plane (one is added if it has none). With ``terrain`` (a
    :class:`hopftrack.env.terrain.TerrainGrid`): a heightfield geom of that grid and
    ``terrain.boxes`` box geoms (all parked below the ground until the env places them) take over
    the plane's contacts and friction; the plane then no longer collides and lies under the
    lowest ground, and the sensors read contacts with any geom of the world body."""
    floor = "hopftrack_floor"
    if not any(g.type == mujoco.mjtGeom.mjGEOM_PLANE for g in spec.geoms):
        plane = spec.worldbody.add_geom(name=floor, type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05])
    else:
        plane = next(g for g in spec.geoms if g.type == mujoco.mjtGeom.mjGEOM_PLANE)
        if not plane.name:
            plane.name = floor
    if terrain is None:
        return plane.name, [plane.name]
    from hopftrack.env.terrain import HEIGHT_RANGE, PARKED_Z

    size = terrain.mjcf_size()
    field = spec.add_hfield(name=TERRAIN_GEOM, nrow=terrain.nrow, ncol=terrain.ncol, size=size)
    field.userdata = list(np.full(terrain.nrow * terrain.ncol, -HEIGHT_RANGE[0] / size[2]))
    cx, cy = terrain.center
    geoms = [spec.worldbody.add_geom(name=TERRAIN_GEOM, type=mujoco.mjtGeom.mjGEOM_HFIELD, hfieldname=TERRAIN_GEOM,
                                     pos=[cx, cy, HEIGHT_RANGE[0]])]
    for k in range(terrain.boxes):  # spread along the lane in order: the compiler's bounding-volume tree
        x = terrain.x0 + (k + 0.5) * 2 * terrain.half_size[0] / terrain.boxes  # then groups neighbours
        geoms.append(spec.worldbody.add_geom(name=f"{TERRAIN_GEOM}_box{k}", type=mujoco.mjtGeom.mjGEOM_BOX,
                                             size=[0.1, 0.1, 0.1], pos=[x, 0, PARKED_Z]))
    for geom in geoms:
        for attr in ("contype", "conaffinity", "condim", "friction", "priority", "solref", "solimp", "material"):
            setattr(geom, attr, getattr(plane, attr))
    plane.contype = plane.conaffinity = 0
    plane.pos = [plane.pos[0], plane.pos[1], HEIGHT_RANGE[0] - 0.01]
    return "", [g.name for g in geoms]


def _add_sensors(spec: mujoco.MjSpec, trunk: str, bodies: dict, actuators: list[str], robot_sensors: bool,
                 floor: str) -> None:
    """Adds hopftrack's sensors (see the module docstring) to ``spec``; the contact sensors read
    contacts with the geom ``floor`` ("": with any geom of the world body)."""
    trunk_body = spec.body(trunk)
    trunk_body.add_site(name="hopftrack_base", pos=[0, 0, 0])

    def contact(name: str, body: str) -> None:
        spec.add_sensor(
            name=name,
            type=mujoco.mjtSensor.mjSENS_CONTACT,
            objtype=mujoco.mjtObj.mjOBJ_BODY,
            objname=body,
            reftype=mujoco.mjtObj.mjOBJ_GEOM if floor else mujoco.mjtObj.mjOBJ_BODY,
            refname=floor or "world",
            intprm=[1, 0, 1],  # data="found", reduce none, num 1
        )

    spec.add_sensor(
        name="base_linvel",
        type=mujoco.mjtSensor.mjSENS_VELOCIMETER,
        objtype=mujoco.mjtObj.mjOBJ_SITE,
        objname="hopftrack_base",
    )
    for leg in LEGS:
        contact(f"{leg}_foot_contact", bodies[f"{leg}_calf"])
    contact("trunk_body_contact", trunk)
    for leg in LEGS:
        for part in ("hip", "thigh"):
            contact(f"{leg}_{part}_body_contact", bodies[f"{leg}_{part}"])
    for name, act in zip(JOINT_NAMES, actuators):
        spec.add_sensor(
            name=f"{name}_torque",
            type=mujoco.mjtSensor.mjSENS_ACTUATORFRC,
            objtype=mujoco.mjtObj.mjOBJ_ACTUATOR,
            objname=act,
        )
    if robot_sensors:
        spec.add_sensor(name="accelerometer", type=mujoco.mjtSensor.mjSENS_ACCELEROMETER,
                        objtype=mujoco.mjtObj.mjOBJ_SITE, objname="hopftrack_base")
        for leg in LEGS:  # data: force; reduce: net force (world frame); one result
            spec.add_sensor(name=f"{leg}_foot_force", type=mujoco.mjtSensor.mjSENS_CONTACT,
                            objtype=mujoco.mjtObj.mjOBJ_BODY, objname=bodies[f"{leg}_calf"], intprm=[2, 3, 1])


def load_robot(
    path: str | os.PathLike | None = None,
    joint_map: dict[str, str] | None = None,
    *,
    nominal: np.ndarray | None = None,
    link_length: float = 0.213,
    theta0: float = 0.9,
    kp: float = DEFAULT_KP,
    kd: float = DEFAULT_KD,
    timestep: float = DEFAULT_TIMESTEP,
    robot_sensors: bool = False,
    terrain=None,
) -> Robot:
    """Loads a 12-joint quadruped MJCF and adds hopftrack's sensors.

    ``path`` defaults to our own Go1 (``go1.xml`` beside this module). ``joint_map`` maps the
    canonical names ``FR_hip, FR_thigh, FR_calf, ... RL_calf`` to the file's joint names; it
    defaults to ``<canonical>_joint`` (our file's and MuJoCo Menagerie's convention). Every joint
    must be driven by exactly one actuator; position actuators get the gains ``kp``/``kd``.
    The nominal pose defaults to ab/ad +-0.1 (right +, left -), thigh ``theta0``, knee
    ``-2 theta0``: the foot then stands under the hip. ``robot_sensors`` adds the accelerometer
    and the foot force sensors. ``terrain`` (a :class:`hopftrack.env.terrain.TerrainGrid`)
    puts a heightfield in place of the floor plane (:func:`_add_ground`).

    Steps: :func:`_check_arguments`, :func:`_parse`, :func:`_find_parts` (trunk, leg bodies,
    actuators), :func:`_add_ground`, :func:`_add_sensors`, compile, :func:`_set_servo_gains`, :func:`_sensor_slices`,
    :func:`_standing_pose`.
    """
    path = default_xml() if path is None else os.fspath(path)
    joint_map = joint_map or {n: f"{n}_joint" for n in JOINT_NAMES}
    _check_arguments(path, joint_map, kp, kd, timestep)
    spec = _parse(path)
    trunk, bodies, act_names = _find_parts(spec, path, joint_map)
    ground, ground_names = _add_ground(spec, terrain)
    _add_sensors(spec, trunk, bodies, act_names, robot_sensors, ground)
    changes = _apply_physics(spec, joint_map, timestep)
    model = spec.compile()
    jid = [model.joint(joint_map[n]).id for n in JOINT_NAMES]
    aid = np.array([model.actuator(a).id for a in act_names])
    changes += _set_servo_gains(model, aid, kp, kd)
    if nominal is None:
        nominal = np.tile([0.0, theta0, -2.0 * theta0], 4)
        nominal[[0, 6]] = 0.1  # right legs
        nominal[[3, 9]] = -0.1  # left legs
    nominal = np.asarray(nominal, dtype=float)
    qpos_adr = model.jnt_qposadr[jid]
    trunk_id = model.body(trunk).id
    home, height = _standing_pose(model, qpos_adr, nominal, trunk_id,
                                  {model.joint(joint_map[f"{leg}_calf"]).bodyid[0] for leg in LEGS})
    return Robot(
        model=model, nominal=nominal, link_length=float(link_length), theta0=float(theta0),
        thigh_sign=-1.0, knee_sign=-1.0, kp=float(kp), kd=float(kd),
        substeps=int(round(CONTROL_DT / timestep)), qpos_adr=qpos_adr.copy(), qvel_adr=model.jnt_dofadr[jid].copy(),
        actuator=aid, sensor=_sensor_slices(model), trunk_body=trunk_id, home_qpos=home, standing_height=height,
        changes=tuple(changes), ground_geoms=tuple(model.geom(g).id for g in ground_names),
    )


def _check_arguments(path: str, joint_map: dict, kp: float, kd: float, timestep: float) -> None:
    if not os.path.isfile(path):
        raise RobotError(f"robot file {path!r} does not exist; pass the path of an MJCF file")
    missing = [n for n in JOINT_NAMES if n not in joint_map]
    if missing:
        raise RobotError(f"joint map lacks {missing}; map each of {list(JOINT_NAMES)}")
    if not (0.0 < timestep <= 0.01) or round(CONTROL_DT / timestep, 6) % 1:
        raise RobotError(f"timestep {timestep} must divide the control step {CONTROL_DT} s")
    if not (kp > 0 and kd >= 0):
        raise RobotError(f"gains kp={kp}, kd={kd}: need kp > 0 and kd >= 0")


def _parse(path: str) -> mujoco.MjSpec:
    try:
        return mujoco.MjSpec.from_file(path)
    except Exception as exc:  # mujoco raises ValueError with a multi-line message
        raise RobotError(f"cannot parse {path!r}: {str(exc).splitlines()[0]}") from None


def _find_parts(spec: mujoco.MjSpec, path: str, joint_map: dict) -> tuple[str, dict, list[str]]:
    """The trunk body (the free joint's), each canonical joint's body, each joint's actuator."""
    joints = {j.name: j for j in spec.joints}
    free = [j for j in spec.joints if j.type == mujoco.mjtJoint.mjJNT_FREE]
    if len(free) != 1:
        raise RobotError(f"{path!r} needs exactly one free joint (the trunk), found {len(free)}")
    bodies: dict[str, str] = {}
    for n in JOINT_NAMES:
        if joint_map[n] not in joints:
            raise RobotError(f"joint {joint_map[n]!r} (for {n}) is not in {path!r}")
        bodies[n] = joints[joint_map[n]].parent.name
    act_names: list[str] = []
    for n in JOINT_NAMES:
        acts = [a for a in spec.actuators if a.target == joint_map[n]]
        if len(acts) != 1:
            raise RobotError(f"joint {joint_map[n]!r} needs exactly one actuator, has {len(acts)}")
        if not acts[0].name:
            acts[0].name = f"hopftrack_{n}"
        act_names.append(acts[0].name)
    return free[0].parent.name, bodies, act_names


def _apply_physics(spec: mujoco.MjSpec, joint_map: dict, timestep: float) -> list[str]:
    """Our timestep, integrator, armature and joint damping; returns what differed in the file."""
    changes = []
    if abs(spec.option.timestep - timestep) > 1e-12:
        changes.append(f"timestep {spec.option.timestep:g} -> {timestep:g} s")
    spec.option.timestep = timestep
    if spec.option.integrator != INTEGRATOR:
        name = lambda i: mujoco.mjtIntegrator(i).name.removeprefix("mjINT_")  # noqa: E731
        changes.append(f"integrator {name(spec.option.integrator)} -> {name(INTEGRATOR)}")
        spec.option.integrator = INTEGRATOR
    joints = {j.name: j for j in spec.joints}
    for n in JOINT_NAMES:
        j, part = joints[joint_map[n]], n.split("_")[1]
        arm = float(np.ravel(j.armature)[0]) if np.size(j.armature) else 0.0
        if abs(arm - ARMATURE[part]) > 1e-9:
            changes.append(f"{n} armature {arm:g} -> {ARMATURE[part]:g}")
            j.armature = ARMATURE[part]
        damp = float(np.ravel(j.damping)[0])
        if abs(damp - JOINT_DAMPING) > 1e-9:
            changes.append(f"{n} damping {damp:g} -> {JOINT_DAMPING:g}")
            j.damping = np.full_like(np.asarray(j.damping, float), JOINT_DAMPING) if np.ndim(j.damping) else JOINT_DAMPING
    return changes


def _set_servo_gains(model: mujoco.MjModel, aid: np.ndarray, kp: float, kd: float) -> list[str]:
    """Position servos: force = kp (ctrl - q) - kd qdot. Returns what differed in the file."""
    changes = []
    old_kp, old_kd = model.actuator_gainprm[aid, 0], -model.actuator_biasprm[aid, 2]
    if not np.allclose(old_kp, kp) or not np.allclose(old_kd, kd):
        changes.append(f"servo gains kp {np.unique(np.round(old_kp, 3)).tolist()} -> {kp:g}, "
                       f"kd {np.unique(np.round(old_kd, 3)).tolist()} -> {kd:g}")
    model.actuator_gainprm[aid, 0] = kp
    model.actuator_biasprm[aid, 0] = 0.0
    model.actuator_biasprm[aid, 1] = -kp
    model.actuator_biasprm[aid, 2] = -kd
    return changes


def _sensor_slices(model: mujoco.MjModel) -> dict[str, slice]:
    def block(first: str, size: int) -> slice:
        adr = int(model.sensor(first).adr[0])
        return slice(adr, adr + size)

    out = {
        "base_linvel": block("base_linvel", 3),
        "foot_contact": _consecutive(model, [f"{leg}_foot_contact" for leg in LEGS]),
        "body_contact": _consecutive(model, ["trunk_body_contact"]
                                     + [f"{leg}_{p}_body_contact" for leg in LEGS for p in ("hip", "thigh")]),
        "torque": _consecutive(model, [f"{n}_torque" for n in JOINT_NAMES]),
    }
    names = {model.sensor(i).name for i in range(model.nsensor)}
    if "accelerometer" in names:
        out["accelerometer"] = block("accelerometer", 3)
        out["foot_force"] = block("FR_foot_force", 12)  # added in leg order, 3 each
    return out


def _standing_pose(model: mujoco.MjModel, qpos_adr: np.ndarray, nominal: np.ndarray, trunk_id: int,
                   foot_bodies: set) -> tuple[np.ndarray, float]:
    """The home qpos: the nominal joint pose, the trunk raised until the lowest foot touches the floor."""
    home = model.qpos0.copy()
    home[qpos_adr] = nominal
    data = mujoco.MjData(model)
    data.qpos[:] = home
    mujoco.mj_kinematics(model, data)
    free_adr = model.jnt_qposadr[model.body_jntadr[trunk_id]]
    lowest = min(
        data.geom_xpos[g, 2] - model.geom_size[g, 0]
        for g in range(model.ngeom)
        if model.geom_bodyid[g] in foot_bodies and model.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE
    )
    home[free_adr + 2] += -lowest + 1e-3
    return home, float(home[free_adr + 2])


def _consecutive(model: mujoco.MjModel, names: list[str]) -> slice:
    adr = [int(model.sensor(n).adr[0]) for n in names]
    if adr != list(range(adr[0], adr[0] + len(adr))):
        raise RobotError(f"sensors {names} are not consecutive")
    return slice(adr[0], adr[0] + len(adr))
