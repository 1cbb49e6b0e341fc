<?xml version="1.0"?>
<!--
  The PHYSICAL 2-link free-floating space robot of the paper (section 4, Table 1): a base body
  and two links in the xy plane, no gravity. The root link `base` is the base's centre of mass;
  load it with a planar root joint, pin.buildModelFromUrdf(path, pin.JointModelPlanar())
  (nq = 4: x, y, cos, sin; nv = 3), as adaptive_tracking.space_robot.floating_robot_models does.
  Its reduced dynamics (base translation eliminated by zero linear momentum, system centre of
  mass at the origin) equal space_robot_2link.urdf's, the equivalent fixed-base arm (tests).

  Table 1: base m0 = 40 kg, I0 = 6.667 kg m^2, b0 = 0.5 m (base centre of mass to joint 1);
  link 1 m1 = 4 kg, I1 = 0.333 kg m^2, a1 = 0.5 m (joint 1 to its centre of mass),
  b1 = 0.5 m (centre of mass to joint 2); link 2 m2 = 3 kg, I2 = 0.25 kg m^2, a2 = 0.5 m,
  b2 = 0.5 m (centre of mass to the end effector).
  The numbers fit a 1 m x 1 m square plate base (m0 s^2 / 6 = 6.667) with joint 1 on its edge,
  and uniform 1 m rods (m L^2 / 12 = 0.333, 0.25): the visuals draw that.
  Ixx = Iyy = Izz / 2 (planar lamina: physically valid); planar motion makes them irrelevant.
-->
<robot name="space_robot_2link_floating">
  <link name="base">
    <inertial>
      <origin xyz="0.0 0 0" rpy="0 0 0"/>
      <mass value="40.0"/>
      <inertia ixx="3.3335" ixy="0" ixz="0" iyy="3.3335" iyz="0" izz="6.667"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="1.0 1.0 0.2"/></geometry>
      <material name="grey"><color rgba="0.6 0.6 0.65 1"/></material>
    </visual>
  </link>
  <!-- q1: at b0 from the base's centre of mass -->
  <joint name="joint1" type="revolute">
    <parent link="base"/>
    <child link="link1"/>
    <origin xyz="0.5 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000.0" velocity="100.0"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.1665" ixy="0" ixz="0" iyy="0.1665" iyz="0" izz="0.333"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <geometry><box size="1.0 0.08 0.06"/></geometry>
      <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.08"/></geometry>
      <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>
    </visual>
  </link>
  <!-- q2: at a1 + b1 along link 1 -->
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000.0" velocity="100.0"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="3.0"/>
      <inertia ixx="0.125" ixy="0" ixz="0" iyy="0.125" iyz="0" izz="0.25"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <geometry><box size="1.0 0.07 0.06"/></geometry>
      <material name="orange"><color rgba="0.9 0.5 0.1 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.08"/></geometry>
      <material name="orange"><color rgba="0.9 0.5 0.1 1"/></material>
    </visual>
  </link>
  <joint name="end_effector_joint" type="fixed">
    <parent link="link2"/>
    <child link="end_effector"/>
    <origin xyz="1.0 0 0" rpy="0 0 0"/>
  </joint>
  <link name="end_effector">
    <visual>
      <geometry><sphere radius="0.05"/></geometry>
      <material name="red"><color rgba="0.8 0.1 0.1 1"/></material>
    </visual>
  </link>
</robot>
