<!--
  hopftrack's own Go1-class quadruped, written from ../shared/robot/go1_facts.md (Unitree's
  published figures). Collision primitives only, no meshes. Frame: x forward, y left, z up.

  Deliberate simplifications, each so that the model is exactly left/right mirror-symmetric
  (the mirror-symmetry loss and its tests rely on it):
    * trunk centre of mass at y = 0 (published: 0.002) and its inertia symmetrised;
    * calf centre of mass at y = 0 (published: 0.00098) and its inertia symmetrised;
    * right-leg inertias are the exact mirror images of the left-leg ones.
  Inertias are given as fullinertia (Ixx Iyy Izz Ixy Ixz Iyz) in the body frame, computed from
  the published principal inertias and frames.

  Actuators: position servos on the joints (gear 1, so actuator force = joint torque) with the
  published effort limits as forcerange and the reflected rotor inertia as armature.
  kp / kd below are the project's defaults (docs/robot.md says how they were chosen); the robot
  module can override them at load time.
-->
<mujoco model="hopftrack_go1">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" iterations="20" ls_iterations="20"/>

  <default>
    <default class="go1">
      <geom contype="2" conaffinity="1" friction="0.8 0.02 0.01" rgba="0.25 0.25 0.28 1"/>
      <joint damping="0.05" frictionloss="0.1"/>
      <position kp="100" kv="2.5" inheritrange="0"/>
      <default class="abduction">
        <joint axis="1 0 0" range="-0.863 0.863" armature="0.00403"/>
        <position forcerange="-23.7 23.7"/>
      </default>
      <default class="hip">
        <joint axis="0 1 0" range="-0.686 4.501" armature="0.00403"/>
        <position forcerange="-23.7 23.7"/>
      </default>
      <default class="knee">
        <joint axis="0 1 0" range="-2.818 -0.888" armature="0.00906"/>
        <position forcerange="-35.55 35.55"/>
      </default>
      <default class="thigh_geom">
        <geom type="capsule" size="0.015" rgba="0.75 0.75 0.78 1"/>
      </default>
      <default class="calf_geom">
        <geom type="capsule" size="0.01" rgba="0.2 0.2 0.22 1"/>
      </default>
      <default class="foot">
        <geom type="sphere" size="0.023" pos="0 0 -0.213" friction="0.8 0.02 0.01" rgba="0.1 0.1 0.1 1"/>
      </default>
    </default>
  </default>

  <visual>
    <headlight ambient="0.35 0.35 0.35" diffuse="0.6 0.6 0.6" specular="0.1 0.1 0.1"/>
    <global offwidth="1280" offheight="720" azimuth="120" elevation="-20"/>
  </visual>

  <asset>
    <texture type="skybox" builtin="gradient" rgb1="0.55 0.7 0.85" rgb2="0.1 0.15 0.25" width="512" height="3072"/>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.84 0.86" rgb2="0.68 0.70 0.73" width="512" height="512"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true" reflectance="0.05"/>
  </asset>

  <worldbody>
    <light name="sun" pos="0 0 4" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="0 0 0.05" material="grid" contype="1" conaffinity="2" friction="0.8 0.02 0.01"/>

    <body name="trunk" pos="0 0 0.278" childclass="go1">
      <camera name="track" mode="trackcom" pos="0.3 -1.6 0.4" xyaxes="1 0.2 0 0 0.2 1"/>
      <camera name="side" mode="track" pos="0 -1.2 0.05" xyaxes="1 0 0 0 0 1"/>
      <freejoint name="root"/>
      <inertial pos="0.0223 0 -0.0005" mass="5.204"
                fullinertia="0.0168128 0.0630095 0.0716547 0 -0.000294553 0"/>
      <geom name="trunk" type="box" size="0.13 0.09 0.05" rgba="0.85 0.85 0.88 1"/>
      <geom name="head" type="sphere" size="0.06" pos="0.24 0 0" rgba="0.85 0.85 0.88 1"/>
      <site name="imu" pos="-0.0159 0 -0.0062"/>

      <body name="FR_hip" pos="0.1881 -0.04675 0">
        <inertial pos="-0.0049166 0.00762615 -8.865e-05" mass="0.68"
                  fullinertia="0.00039938 0.000733419 0.000468422 1.45897e-05 1.24609e-06 -1.57518e-06"/>
        <joint name="FR_hip_joint" class="abduction"/>
        <geom name="FR_hip" type="capsule" size="0.05" fromto="0 -0.02 0 0 -0.04 0"/>
        <body name="FR_thigh" pos="0 -0.08 0">
          <inertial pos="-0.00304722 0.019315 -0.0305004" mass="1.009"
                    fullinertia="0.0045988 0.00468922 0.000817448 -6.13737e-05 -0.00022753 -0.000610808"/>
          <joint name="FR_thigh_joint" class="hip"/>
          <geom name="FR_thigh" class="thigh_geom" fromto="-0.02 0 0 -0.02 0 -0.16"/>
          <geom class="thigh_geom" fromto="0 0 0 -0.02 0 -0.1"/>
          <geom class="thigh_geom" fromto="-0.02 0 -0.16 0 0 -0.2"/>
          <body name="FR_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0 -0.146197" mass="0.195862"
                      fullinertia="0.00148449 0.00149764 3.60682e-05 0 -1.772e-05 0"/>
            <joint name="FR_calf_joint" class="knee"/>
            <geom class="calf_geom" fromto="0 0 0 0.02 0 -0.13"/>
            <geom class="calf_geom" fromto="0.02 0 -0.13 0 0 -0.2"/>
            <geom name="FR_foot" class="foot"/>
          </body>
        </body>
      </body>

      <body name="FL_hip" pos="0.1881 0.04675 0">
        <inertial pos="-0.0049166 -0.00762615 -8.865e-05" mass="0.68"
                  fullinertia="0.00039938 0.000733419 0.000468422 -1.45897e-05 1.24609e-06 1.57518e-06"/>
        <joint name="FL_hip_joint" class="abduction"/>
        <geom name="FL_hip" type="capsule" size="0.05" fromto="0 0.02 0 0 0.04 0"/>
        <body name="FL_thigh" pos="0 0.08 0">
          <inertial pos="-0.00304722 -0.019315 -0.0305004" mass="1.009"
                    fullinertia="0.0045988 0.00468922 0.000817448 6.13737e-05 -0.00022753 0.000610808"/>
          <joint name="FL_thigh_joint" class="hip"/>
          <geom name="FL_thigh" class="thigh_geom" fromto="-0.02 0 0 -0.02 0 -0.16"/>
          <geom class="thigh_geom" fromto="0 0 0 -0.02 0 -0.1"/>
          <geom class="thigh_geom" fromto="-0.02 0 -0.16 0 0 -0.2"/>
          <body name="FL_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0 -0.146197" mass="0.195862"
                      fullinertia="0.00148449 0.00149764 3.60682e-05 0 -1.772e-05 0"/>
            <joint name="FL_calf_joint" class="knee"/>
            <geom class="calf_geom" fromto="0 0 0 0.02 0 -0.13"/>
            <geom class="calf_geom" fromto="0.02 0 -0.13 0 0 -0.2"/>
            <geom name="FL_foot" class="foot"/>
          </body>
        </body>
      </body>

      <body name="RR_hip" pos="-0.1881 -0.04675 0">
        <inertial pos="0.0049166 0.00762615 -8.865e-05" mass="0.68"
                  fullinertia="0.00039938 0.000733419 0.000468422 -1.45897e-05 -1.24609e-06 -1.57518e-06"/>
        <joint name="RR_hip_joint" class="abduction"/>
        <geom name="RR_hip" type="capsule" size="0.05" fromto="0 -0.02 0 0 -0.04 0"/>
        <body name="RR_thigh" pos="0 -0.08 0">
          <inertial pos="-0.00304722 0.019315 -0.0305004" mass="1.009"
                    fullinertia="0.0045988 0.00468922 0.000817448 -6.13737e-05 -0.00022753 -0.000610808"/>
          <joint name="RR_thigh_joint" class="hip"/>
          <geom name="RR_thigh" class="thigh_geom" fromto="-0.02 0 0 -0.02 0 -0.16"/>
          <geom class="thigh_geom" fromto="0 0 0 -0.02 0 -0.1"/>
          <geom class="thigh_geom" fromto="-0.02 0 -0.16 0 0 -0.2"/>
          <body name="RR_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0 -0.146197" mass="0.195862"
                      fullinertia="0.00148449 0.00149764 3.60682e-05 0 -1.772e-05 0"/>
            <joint name="RR_calf_joint" class="knee"/>
            <geom class="calf_geom" fromto="0 0 0 0.02 0 -0.13"/>
            <geom class="calf_geom" fromto="0.02 0 -0.13 0 0 -0.2"/>
            <geom name="RR_foot" class="foot"/>
          </body>
        </body>
      </body>

      <body name="RL_hip" pos="-0.1881 0.04675 0">
        <inertial pos="0.0049166 -0.00762615 -8.865e-05" mass="0.68"
                  fullinertia="0.00039938 0.000733419 0.000468422 1.45897e-05 -1.24609e-06 1.57518e-06"/>
        <joint name="RL_hip_joint" class="abduction"/>
        <geom name="RL_hip" type="capsule" size="0.05" fromto="0 0.02 0 0 0.04 0"/>
        <body name="RL_thigh" pos="0 0.08 0">
          <inertial pos="-0.00304722 -0.019315 -0.0305004" mass="1.009"
                    fullinertia="0.0045988 0.00468922 0.000817448 6.13737e-05 -0.00022753 0.000610808"/>
          <joint name="RL_thigh_joint" class="hip"/>
          <geom name="RL_thigh" class="thigh_geom" fromto="-0.02 0 0 -0.02 0 -0.16"/>
          <geom class="thigh_geom" fromto="0 0 0 -0.02 0 -0.1"/>
          <geom class="thigh_geom" fromto="-0.02 0 -0.16 0 0 -0.2"/>
          <body name="RL_calf" pos="0 0 -0.213">
            <inertial pos="0.00429862 0 -0.146197" mass="0.195862"
                      fullinertia="0.00148449 0.00149764 3.60682e-05 0 -1.772e-05 0"/>
            <joint name="RL_calf_joint" class="knee"/>
            <geom class="calf_geom" fromto="0 0 0 0.02 0 -0.13"/>
            <geom class="calf_geom" fromto="0.02 0 -0.13 0 0 -0.2"/>
            <geom name="RL_foot" class="foot"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="FR_hip" joint="FR_hip_joint" class="abduction"/>
    <position name="FR_thigh" joint="FR_thigh_joint" class="hip"/>
    <position name="FR_calf" joint="FR_calf_joint" class="knee"/>
    <position name="FL_hip" joint="FL_hip_joint" class="abduction"/>
    <position name="FL_thigh" joint="FL_thigh_joint" class="hip"/>
    <position name="FL_calf" joint="FL_calf_joint" class="knee"/>
    <position name="RR_hip" joint="RR_hip_joint" class="abduction"/>
    <position name="RR_thigh" joint="RR_thigh_joint" class="hip"/>
    <position name="RR_calf" joint="RR_calf_joint" class="knee"/>
    <position name="RL_hip" joint="RL_hip_joint" class="abduction"/>
    <position name="RL_thigh" joint="RL_thigh_joint" class="hip"/>
    <position name="RL_calf" joint="RL_calf_joint" class="knee"/>
  </actuator>


  <!-- Sensors are added by hopftrack.robot.load_robot (the same way for any quadruped MJCF). -->


  <keyframe>
    <key name="home" qpos="0 0 0.278 1 0 0 0  0.1 0.9 -1.8  -0.1 0.9 -1.8  0.1 0.9 -1.8  -0.1 0.9 -1.8"
         ctrl="0.1 0.9 -1.8  -0.1 0.9 -1.8  0.1 0.9 -1.8  -0.1 0.9 -1.8"/>
  </keyframe>
</mujoco>
