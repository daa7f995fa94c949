"""Our MuJoCo Go1 as a robot behind the low-level interface: motor PD on the robot side, LowState out.

:class:`SimRobot` has no I/O and no clock (``sim_server`` adds both). Each physics step (the env's
settings: ``EnvConfig().physics``, 5 ms, implicit-fast) it applies the last LowCmd as the Go1's
motor boards do, per motor i of 0..11:

    tau_i = Kp_i (q*_i - q_i) + Kd_i (dq*_i - dq_i) + tau_ff_i,   clipped to the motor's torque limit

with the position term off when ``q* = PosStopF`` (2.146e9) and the velocity term off when
``dq* = VelStopF`` (16000), and no torque at all unless ``mode`` is 0x0A (servo). The PD runs in
MuJoCo's position actuators (their gains set per step), so the damping is integrated implicitly,
as in the training env; kp 100, kd 2.5 and no feed-forward give exactly the env's servo.

What a LowState carries (``wire.LOW_STATE``):

| field | value in the simulation |
|---|---|
| `imu.quaternion` | the trunk's orientation (w, x, y, z), world frame |
| `imu.gyroscope` | trunk angular velocity, trunk frame (rad/s) |
| `imu.accelerometer` | specific force at the `imu` site, site frame (m/s^2, +9.81 on z at rest) |
| `imu.rpy` | roll, pitch, yaw of the quaternion (``hopftrack.env.state.quat_to_rpy``) |
| `motorState[i].q`, `.dq`, `.ddq`, `.tauEst` | joint i of 0..11 (canonical order = the Go1's motor order); tauEst the applied torque |
| `footForce`, `footForceEst` | normal contact force of each foot with the floor (N, int16), legs FR, FL, RR, RL |
| `tick` | simulated time in ms |
| `motorState[12..15].q` | **simulator extra** (slots a Go1 leaves empty): trunk linear velocity in the trunk frame (3), trunk height (1); only the temporary true-state adapter of ``sensors`` reads them |
"""

from __future__ import annotations

import mujoco
import numpy as np

from hopftrack.robot_io import wire

#: Lying pose (hip ab/ad, thigh, knee per leg, rad): the Go1's folded rest pose.
LYING = np.array([0.0, 1.15, -2.7] * 4)


class SimRobot:
    """One simulated Go1; ``step()`` advances one physics timestep under the last command."""

    def __init__(self, start: str = "lying", seed: int = 0, payload: float = 0.0, start_noise: float = 0.0):
        from hopftrack.env.config import EnvConfig
        from hopftrack.env.locomotion import robot_for

        self.robot = r = robot_for(EnvConfig(num_envs=1))
        self.model, self.data = m, d = r.model, mujoco.MjData(r.model)
        self.dt = float(m.opt.timestep)
        self.aid = r.actuator
        m.actuator_ctrllimited[self.aid] = 0
        self.limit = m.actuator_forcerange[self.aid, 1].copy()
        self.free_q = int(m.jnt_qposadr[m.body_jntadr[r.trunk_body]])
        self.free_v = int(m.jnt_dofadr[m.body_jntadr[r.trunk_body]])
        if payload:
            m.body_mass[r.trunk_body] += payload
        self.imu_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "imu")
        if self.imu_site < 0:
            self.imu_site = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, "hopftrack_base")
        feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, m.body(m.jnt_bodyid[j]).name)
                for j in m.actuator_trnid[self.aid[2::3], 0]]
        self.foot_of_body = {b: leg for leg, b in enumerate(feet)}
        self.nominal = np.array(r.nominal, dtype=np.float64)
        rng = np.random.default_rng(seed)
        pose = {"lying": LYING, "standing": self.nominal}[start] + rng.uniform(-start_noise, start_noise, 12)
        self.cmd = {"mode": np.full(12, wire.SERVO_MODE), "q": pose.copy(), "dq": np.zeros(12),
                    "kp": np.full(12, 40.0), "kd": np.full(12, 1.5), "tau": np.zeros(12)}
        self._place(pose)
        self.steps = 0
        for _ in range(int(round(1.0 / self.dt))):  # settle on the floor, held by the motors
            self.step()
        d.time = 0.0
        self.steps = 0
        self.cmd = {"mode": np.zeros(12, dtype=np.int64), "q": np.full(12, wire.POS_STOP),
                    "dq": np.full(12, wire.VEL_STOP), "kp": np.zeros(12), "kd": np.zeros(12), "tau": np.zeros(12)}

    def _place(self, pose: np.ndarray) -> None:
        """Joints at ``pose``, trunk level, raised until the lowest foot touches the floor."""
        m, d = self.model, self.data
        d.qpos[:] = self.robot.home_qpos
        d.qpos[self.robot.qpos_adr] = pose
        d.qvel[:] = 0.0
        mujoco.mj_kinematics(m, d)
        lowest = min(d.geom_xpos[g, 2] - m.geom_size[g, 0] for g in range(m.ngeom)
                     if m.geom_bodyid[g] in self.foot_of_body and m.geom_type[g] == mujoco.mjtGeom.mjGEOM_SPHERE)
        d.qpos[self.free_q + 2] += -lowest + 1e-3
        mujoco.mj_forward(m, d)

    # ---------------------------------------------------------------------------- the motor boards
    def command(self, cmd: dict) -> None:
        """The motor commands of a LowCmd (``wire.motor_commands``), held until the next one."""
        self.cmd = cmd

    def _apply(self) -> None:
        m, d, c, a = self.model, self.data, self.cmd, self.aid
        on = c["mode"] == wire.SERVO_MODE
        pos = on & (np.abs(c["q"]) < wire.POS_STOP / 2)
        vel = on & (np.abs(c["dq"]) < wire.VEL_STOP / 2)
        kp = np.where(pos, c["kp"], 0.0)
        kd = np.where(on, c["kd"], 0.0)
        m.actuator_gainprm[a, 0] = kp
        m.actuator_biasprm[a, 1] = -kp
        m.actuator_biasprm[a, 2] = -kd
        d.ctrl[a] = np.where(pos, c["q"], 0.0)
        ff = np.where(vel, kd * c["dq"], 0.0) + np.where(on, c["tau"], 0.0)
        d.qfrc_applied[self.robot.qvel_adr] = np.clip(ff, -self.limit, self.limit)

    def step(self) -> None:
        self._apply()
        mujoco.mj_step(self.model, self.data)
        self.steps += 1

    # ---------------------------------------------------------------------------- disturbances
    def push(self, vx: float, vy: float) -> None:
        """Adds (vx, vy) m/s to the trunk's horizontal velocity (world frame)."""
        self.data.qvel[self.free_v:self.free_v + 2] += (vx, vy)

    # ---------------------------------------------------------------------------- what the robot measures
    @property
    def time(self) -> float:
        return float(self.data.time)

    def joint_pos(self) -> np.ndarray:
        return self.data.qpos[self.robot.qpos_adr].copy()

    def base_linvel(self) -> np.ndarray:
        from hopftrack.env.state import rotate_to_body

        q = self.data.qpos[self.free_q + 3:self.free_q + 7]
        return rotate_to_body(q, self.data.qvel[self.free_v:self.free_v + 3])

    def foot_forces(self) -> np.ndarray:
        m, d = self.model, self.data
        out, f6 = np.zeros(4), np.zeros(6)
        for i in range(d.ncon):
            c = d.contact[i]
            for g in (c.geom1, c.geom2):
                leg = self.foot_of_body.get(int(m.geom_bodyid[g]))
                if leg is not None:
                    mujoco.mj_contactForce(m, d, i, f6)
                    out[leg] += abs(f6[0])
        return out

    def accelerometer(self) -> np.ndarray:
        acc = np.zeros(6)
        mujoco.mj_rnePostConstraint(self.model, self.data)
        mujoco.mj_objectAcceleration(self.model, self.data, mujoco.mjtObj.mjOBJ_SITE, self.imu_site, acc, 1)
        return acc[3:]

    def low_state(self) -> np.ndarray:
        """The LowState record of the current physics state (``wire.seal`` it to send)."""
        from hopftrack.env.state import quat_to_rpy

        d, r = self.data, self.robot
        msg = np.zeros((), dtype=wire.LOW_STATE)
        quat = d.qpos[self.free_q + 3:self.free_q + 7]
        imu = msg["imu"]
        imu["quaternion"] = quat
        imu["gyroscope"] = d.qvel[self.free_v + 3:self.free_v + 6]
        imu["accelerometer"] = self.accelerometer()
        imu["rpy"] = quat_to_rpy(quat)
        imu["temperature"] = 30
        ms = msg["motorState"]
        tau = d.actuator_force[self.aid] + d.qfrc_applied[r.qvel_adr]
        ms["mode"][:12] = wire.SERVO_MODE
        ms["q"][:12] = d.qpos[r.qpos_adr]
        ms["dq"][:12] = d.qvel[r.qvel_adr]
        ms["ddq"][:12] = np.clip(d.qacc[r.qvel_adr], -32768, 32767).astype(np.int16)
        ms["tauEst"][:12] = wire.fixed(tau, wire.TAU_EST_SCALE)
        ms["temperature"][:12] = 30
        ms["q"][12:15] = self.base_linvel()
        ms["q"][15] = d.qpos[self.free_q + 2]
        force = np.clip(np.round(self.foot_forces()), -32768, 32767).astype(np.int16)
        msg["footForce"] = force
        msg["footForceEst"] = force
        msg["tick"] = int(round(d.time * 1000.0)) % (1 << 32)
        return msg

    def fallen(self) -> bool:
        """The trunk tilted beyond 0.8 rad (the training env's roll / pitch threshold; its height
        threshold would count lying down as a fall)."""
        from hopftrack.env.state import quat_to_rpy

        rpy = quat_to_rpy(self.data.qpos[self.free_q + 3:self.free_q + 7])
        return bool(not np.isfinite(rpy).all() or max(abs(rpy[0]), abs(rpy[1])) > 0.8)
