<!-- Simplified R1 humanoid (IIT) built from its published kinematics, primitive visual geoms only.
     Robot frame: base on the floor at the origin, facing +x, z up. Lengths in metres, angles in degrees.
     Joint order follows the real robot: torso heave (linear), torso pitch/roll (parallel mechanism,
     modelled as two hinges), torso yaw, neck pitch, neck yaw. Positive pitch leans/looks DOWN
     (rotation about +y turns +x toward -z). Eyes (head camera) are 1.12 m above the floor at zero heave.
     Arms are static. All geoms have contype=conaffinity=0: the robot is driven kinematically by position
     actuators and nothing in the world collides. -->
<mujoco model="r1">
  <default>
    <default class="r1">
      <geom contype="0" conaffinity="0" group="0" rgba="0.92 0.92 0.94 1"/>
      <joint damping="0" armature="0.05" limited="true" solreflimit="0.004 1"/>
      <position dampratio="1.3"/>
      <default class="r1_dark">
        <geom rgba="0.15 0.16 0.18 1"/>
      </default>
    </default>
  </default>

  <worldbody>
    <body name="r1_base" pos="0 0 0" childclass="r1">
      <!-- mobile base: round body on two drive wheels and casters -->
      <geom name="r1_base_shell" type="cylinder" size="0.26 0.08" pos="0 0 0.16"/>
      <geom name="r1_base_bumper" class="r1_dark" type="cylinder" size="0.265 0.02" pos="0 0 0.09"/>
      <geom name="r1_wheel_l" class="r1_dark" type="cylinder" size="0.09 0.025" pos="0 0.2 0.09" euler="90 0 0"/>
      <geom name="r1_wheel_r" class="r1_dark" type="cylinder" size="0.09 0.025" pos="0 -0.2 0.09" euler="90 0 0"/>
      <geom name="r1_caster_f" class="r1_dark" type="sphere" size="0.04" pos="0.18 0 0.04"/>
      <geom name="r1_caster_b" class="r1_dark" type="sphere" size="0.04" pos="-0.18 0 0.04"/>
      <geom name="r1_column" class="r1_dark" type="box" size="0.05 0.05 0.12" pos="0 0 0.36"/>
      <body name="r1_heave" pos="0 0 0">
        <inertial pos="0 0 0.5" mass="30" diaginertia="1 1 1"/>
        <joint name="torso_heave" type="slide" axis="0 0 1" range="0 0.17"/>
        <geom name="r1_column_inner" type="box" size="0.04 0.04 0.12" pos="0 0 0.52"/>
        <body name="r1_hip" pos="0 0 0.62">
          <inertial pos="0 0 0.2" mass="12" diaginertia="0.6 0.6 0.3"/>
          <joint name="torso_pitch" type="hinge" axis="0 1 0" range="-30 30"/>
          <joint name="torso_roll" type="hinge" axis="1 0 0" range="-30 30"/>
          <joint name="torso_yaw" type="hinge" axis="0 0 1" range="-60 60"/>
          <geom name="r1_hip_joint" class="r1_dark" type="sphere" size="0.07"/>
          <geom name="r1_chest" type="box" size="0.10 0.16 0.15" pos="0 0 0.19"/>
          <geom name="r1_chest_panel" class="r1_dark" type="box" size="0.005 0.11 0.09" pos="0.1 0 0.2"/>
          <geom name="r1_shoulder_l" type="sphere" size="0.055" pos="0 0.2 0.3"/>
          <geom name="r1_shoulder_r" type="sphere" size="0.055" pos="0 -0.2 0.3"/>
          <geom name="r1_upperarm_l" type="capsule" size="0.04" fromto="0 0.21 0.3 0 0.23 0.08"/>
          <geom name="r1_upperarm_r" type="capsule" size="0.04" fromto="0 -0.21 0.3 0 -0.23 0.08"/>
          <geom name="r1_forearm_l" class="r1_dark" type="capsule" size="0.035" fromto="0 0.23 0.08 0.03 0.23 -0.13"/>
          <geom name="r1_forearm_r" class="r1_dark" type="capsule" size="0.035" fromto="0 -0.23 0.08 0.03 -0.23 -0.13"/>
          <geom name="r1_hand_l" type="ellipsoid" size="0.03 0.02 0.05" pos="0.035 0.23 -0.18"/>
          <geom name="r1_hand_r" type="ellipsoid" size="0.03 0.02 0.05" pos="0.035 -0.23 -0.18"/>
          <!-- chest RGB-D camera: 0.92 m above the floor at zero heave, pitched 25 deg down at the table.
               MuJoCo cameras look along their -z axis with +y up; xyaxes gives the image right (x) and up (y). -->
          <geom name="r1_torso_cam_mount" class="r1_dark" type="box" size="0.015 0.045 0.015" pos="0.115 0 0.30"/>
          <camera name="torso" pos="0.135 0 0.30" xyaxes="0 -1 0 0.4226 0 0.9063" fovy="45"/>
          <body name="r1_neck" pos="0 0 0.4">
            <inertial pos="0 0 0.1" mass="2" diaginertia="0.02 0.02 0.02"/>
            <joint name="neck_pitch" type="hinge" axis="0 1 0" range="-30 50"/>
            <joint name="neck_yaw" type="hinge" axis="0 0 1" range="-80 80"/>
            <geom name="r1_neck_link" class="r1_dark" type="cylinder" size="0.03 0.03" pos="0 0 0.02"/>
            <geom name="r1_head" type="ellipsoid" size="0.085 0.105 0.085" pos="0 0 0.1"/>
            <geom name="r1_face" class="r1_dark" type="box" size="0.004 0.07 0.04" pos="0.084 0 0.09"/>
            <!-- head RGB-D camera (RealSense-like) between the eyes -->
            <camera name="head" pos="0.1 0 0.1" xyaxes="0 -1 0 0 0 1" fovy="45"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="torso_heave" class="r1" joint="torso_heave" kp="6000" ctrlrange="0 0.17"/>
    <position name="torso_pitch" class="r1" joint="torso_pitch" kp="120" ctrlrange="-0.5236 0.5236"/>
    <position name="torso_roll" class="r1" joint="torso_roll" kp="120" ctrlrange="-0.5236 0.5236"/>
    <position name="torso_yaw" class="r1" joint="torso_yaw" kp="80" ctrlrange="-1.0472 1.0472"/>
    <position name="neck_pitch" class="r1" joint="neck_pitch" kp="15" ctrlrange="-0.5236 0.8727"/>
    <position name="neck_yaw" class="r1" joint="neck_yaw" kp="15" ctrlrange="-1.3963 1.3963"/>
  </actuator>
</mujoco>
