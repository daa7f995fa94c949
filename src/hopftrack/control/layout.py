"""The observation and action layouts, defined once (name, size, quantity, mirror rule); the
slices, the mirror maps (``hopftrack.env.observation``) and the doc tables derive from them.

Part of the controller core (``hopftrack.control``: NumPy only).
"""

from __future__ import annotations

OBS_LAYOUT = (
    ("base_linvel", 3, "base linear velocity, trunk frame (vx, vy, vz) [m/s]", "vy negated"),
    ("target_speed", 1, "commanded speed: v_T, or v_T + u with the integral speed correction (command.speed_integral_gain) [m/s]", "kept"),
    ("reference_speed", 1, "reference speed v_ref of the TG [m/s]", "kept"),
    ("phase_cos", 4, "cos of each leg's TG phase (FR, FL, RR, RL)", "legs swapped"),
    ("phase_sin", 4, "sin of each leg's TG phase", "legs swapped"),
    ("base_height", 1, "base height [m]", "kept"),
    ("rpy", 3, "roll, pitch, yaw - yaw at episode start [rad]", "roll, yaw negated"),
    ("base_angvel", 3, "base angular velocity, trunk frame [rad/s]", "x and z negated"),
    ("joint_pos", 12, "joint positions - nominal pose [rad]", "legs swapped, ab/ad negated"),
    ("joint_vel", 12, "joint velocities [rad/s]", "legs swapped, ab/ad negated"),
    ("prev_action", 14, "previous action", "as the action"),
)
#: Optional channels appended after OBS_LAYOUT (``env.observation``): name -> (meaning, mirror rule).
EXTRA_CHANNELS = {
    "speed_error_ema": ("moving averages of the measured v_c - v_x (v_c: the target_speed channel), one per time constant [m/s]", "kept"),
    "lateral_command": ("commanded lateral speed v_y,c, trunk frame, + = left [m/s]", "negated"),
    "yaw_rate_command": ("commanded yaw rate omega_c, + = turning left [rad/s]", "negated"),
    "foot_force": ("foot force sensor readings / observation.foot_force, clipped to 0..3, per leg FR, FL, RR, RL", "legs swapped"),
}
ACTION_LAYOUT = (
    ("residual", 12, "joint residuals, canonical joint order, x residual_scale [rad]", "legs swapped, ab/ad negated"),
    ("tg_amplitude", 1, "TG amplitude action: A_h' = a0 + a1 abs(a)", "kept"),
    ("tg_period", 1, "TG period action: T' = t0 + t1 abs(a)", "kept"),
)
#: The optional TG action (``env.tg.lift_range``), appended after ACTION_LAYOUT: the swing's knee
#: lift set by the policy, as it sets A_h' and T'.
LIFT_ACTION = ("tg_lift", 1, "TG knee lift action: A_k' = (k_lo + k_hi) / 2 + (k_hi - k_lo) / 2 a; only with "
               "env.tg.lift_range [k_lo, k_hi]", "kept")
OBS_DIM = sum(row[1] for row in OBS_LAYOUT)
ACTION_DIM = sum(row[1] for row in ACTION_LAYOUT)


def action_layout(lift: bool = False) -> tuple:
    """The layout of an action: ACTION_LAYOUT, then (``lift``) the TG's knee lift action."""
    return ACTION_LAYOUT + ((LIFT_ACTION,) if lift else ())


def action_dim(lift: bool = False) -> int:
    return sum(row[1] for row in action_layout(lift))


#: The trunk and joint state an observation is made of: name -> size (docs/deploy.md: units and
#: frames). A controller without a state estimator reads these from the robot (the simulator's
#: true values); one with the estimator computes them from :data:`ROBOT_SENSORS`.
SENSORS = {"base_linvel": 3, "base_height": 1, "rpy": 3, "base_angvel": 3, "joint_pos": 12, "joint_vel": 12}
#: The sensors' units and meanings (docs/deploy.md's table is generated from these): name -> (unit, frame and meaning).
SENSOR_DOC = {
    "base_linvel": ("m/s", "trunk linear velocity (vx forward, vy left, vz up) in the trunk frame"),
    "base_height": ("m", "height of the trunk origin above the ground"),
    "rpy": ("rad", "trunk roll, pitch, yaw: ZYX Euler angles of the trunk in the world frame "
                   "(R = Rz(yaw) Ry(pitch) Rx(roll)); yaw absolute (the controller subtracts the yaw at reset())"),
    "base_angvel": ("rad/s", "trunk angular velocity in the trunk frame (gyroscope)"),
    "joint_pos": ("rad", "joint angles, control.robot.joint_order (nominal pose = control.robot.nominal)"),
    "joint_vel": ("rad/s", "joint velocities, control.robot.joint_order"),
}

#: What a Go1 measures (unitree_legged_sdk 3.8 ``LowState``), the inputs of a controller with the
#: state estimator: name -> size.
ROBOT_SENSORS = {"imu_quaternion": 4, "imu_gyroscope": 3, "imu_accelerometer": 3, "joint_pos": 12, "joint_vel": 12,
                 "foot_force": 4}
ROBOT_SENSOR_DOC = {
    "imu_quaternion": ("1", "trunk orientation (w, x, y, z), trunk -> world (LowState imu.quaternion); its yaw may "
                            "drift (the controller holds the heading relative to the yaw at reset())"),
    "imu_gyroscope": ("rad/s", "trunk angular velocity in the trunk frame (imu.gyroscope)"),
    "imu_accelerometer": ("m/s^2", "specific force in the trunk frame, +9.81 on z at rest (imu.accelerometer)"),
    "joint_pos": ("rad", "joint encoder angles, control.robot.joint_order = the SDK's motor order 0-11 (motorState[i].q)"),
    "joint_vel": ("rad/s", "joint velocities, same order (motorState[i].dq)"),
    "foot_force": ("N", "foot contact force per leg FR, FL, RR, RL (footForce, calibrated to newtons)"),
}


def layout_slices(layout) -> dict[str, slice]:
    out, i = {}, 0
    for name, n, *_ in layout:
        out[name] = slice(i, i + n)
        i += n
    return out


def obs_layout(speed_error_ema=(), steer: bool = False, foot_force: bool = False, lift: bool = False) -> tuple:
    """The layout of an observation: OBS_LAYOUT (its prev_action as long as the action, with the
    knee lift action when ``lift``) plus the speed-error channels, one per time constant in
    ``speed_error_ema`` (s), then (``steer``) the lateral-speed and yaw-rate commands, then
    (``foot_force``) the feet's force readings (the terms' registry order)."""
    base = OBS_LAYOUT
    if lift:
        name, _, what, mirror = OBS_LAYOUT[-1]
        base = OBS_LAYOUT[:-1] + ((name, action_dim(lift), what, mirror),)
    extra = ()
    if speed_error_ema:
        what, mirror = EXTRA_CHANNELS["speed_error_ema"]
        extra += (("speed_error_ema", len(speed_error_ema), what, mirror),)
    if steer:
        extra += tuple((name, 1, *EXTRA_CHANNELS[name]) for name in STEER_CHANNELS)
    if foot_force:
        extra += (("foot_force", 4, *EXTRA_CHANNELS["foot_force"]),)
    return base + extra


#: The steering commands' channels (``observation.steer``), in their order.
STEER_CHANNELS = ("lateral_command", "yaw_rate_command")


def obs_dim(speed_error_ema=(), steer: bool = False, foot_force: bool = False, lift: bool = False) -> int:
    return sum(row[1] for row in obs_layout(speed_error_ema, steer, foot_force, lift))


#: Slices of the action vector by name (``a[:, ACTION["tg_amplitude"]]``; ``tg_lift`` where the
#: action has it).
ACTION = layout_slices(action_layout(lift=True))
