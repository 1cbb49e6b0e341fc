<?xml version="1.0"?>
<!--
  The 2-link free-floating space robot of the paper (section 4, Table 1) as its dynamically
  equivalent FIXED-BASE planar 3R arm (virtual manipulator), pivoting at the system centre of
  mass, which zero momentum keeps fixed at the world origin. Joint base_attitude = q0 (base
  attitude), joint1 = q1, joint2 = q2; all revolute about z, motion in the xy plane, no gravity.

  Numbers (full double precision) from Table 1: m0 = 40 kg, I0 = 6.667 kg m^2, b0 = 0.5 m;
  m1 = 4 kg, I1 = 0.333 kg m^2, a1 = b1 = 0.5 m; m2 = 3 kg, I2 = 0.25 kg m^2, a2 = b2 = 0.5 m;
  M = m0 + m1 + m2 = 47 kg.
    joint1 at       V0 = m0 b0 / M                       = 0.425531914893617 m along link 0's x axis
    joint2 at       V1 = ((m0 + m1) b1 + m0 a1) / M      = 0.8936170212765957 m along link 1's x axis
    end_effector at V2 = (M b2 + (m0 + m1) a2) / M       = 0.9680851063829787 m along link 2's x axis
    link 1: mass m1' = m1 M^2 / (m0 (m0 + m1))          = 5.0204545454545455 kg, centre of mass a1 m0 / M = 0.425531914893617 m
    link 2: mass m2' = m2 M^2 / ((m0 + m1) M)           = 3.2045454545454546 kg, centre of mass a2 (m0 + m1) / M = 0.46808510638297873 m
    link 0: I0 about the pivot; its mass (a token 0.001 kg at the pivot) never enters the
            dynamics: it stays at the fixed pivot and there is no gravity.
  Link inertias about their centres of mass: Izz = I0, I1, I2 (unchanged). Ixx = Iyy = Izz / 2
  (a planar lamina: physically valid, triangle inequality holds); planar motion about z makes
  Ixx, Iyy irrelevant. The reduced inertia of the floating robot equals this arm's (tests).
  Limits: the base attitude turns once per lap of the paper's circle (40 s = 6.4 laps), so it
  gets +-20 pi rad; the arm joints +-2 pi rad.
  Generated from Table 1 by a script; the physical floating robot is space_robot_2link_floating.urdf.
-->
<robot name="space_robot_2link">
  <link name="system_center_of_mass"/>
  <!-- q0: base attitude, about the system centre of mass -->
  <joint name="base_attitude" type="revolute">
    <parent link="system_center_of_mass"/>
    <child link="link0"/>
    <origin xyz="0.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-62.83185307179586" upper="62.83185307179586" effort="1000.0" velocity="100.0"/>
  </joint>

  <link name="link0">
    <inertial>
      <origin xyz="0.0 0 0" rpy="0 0 0"/>
      <mass value="0.001"/>
      <inertia ixx="3.3335" ixy="0" ixz="0" iyy="3.3335" iyz="0" izz="6.667"/>
    </inertial>
    <visual>
      <origin xyz="0.2127659574468085 0 0" rpy="0 0 0"/>
      <geometry><box size="0.425531914893617 0.08 0.04"/></geometry>
      <material name="grey"><color rgba="0.6 0.6 0.65 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.12" length="0.06"/></geometry>
      <material name="grey"><color rgba="0.6 0.6 0.65 1"/></material>
    </visual>
  </link>
  <!-- q1: at V0 along link 0 -->
  <joint name="joint1" type="revolute">
    <parent link="link0"/>
    <child link="link1"/>
    <origin xyz="0.425531914893617 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000.0" velocity="100.0"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.425531914893617 0 0" rpy="0 0 0"/>
      <mass value="5.0204545454545455"/>
      <inertia ixx="0.1665" ixy="0" ixz="0" iyy="0.1665" iyz="0" izz="0.333"/>
    </inertial>
    <visual>
      <origin xyz="0.44680851063829785 0 0" rpy="0 0 0"/>
      <geometry><box size="0.8936170212765957 0.06 0.04"/></geometry>
      <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.06"/></geometry>
      <material name="blue"><color rgba="0.2 0.4 0.8 1"/></material>
    </visual>
  </link>
  <!-- q2: at V1 along link 1 -->
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.8936170212765957 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="1000.0" velocity="100.0"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.46808510638297873 0 0" rpy="0 0 0"/>
      <mass value="3.2045454545454546"/>
      <inertia ixx="0.125" ixy="0" ixz="0" iyy="0.125" iyz="0" izz="0.25"/>
    </inertial>
    <visual>
      <origin xyz="0.48404255319148937 0 0" rpy="0 0 0"/>
      <geometry><box size="0.9680851063829787 0.05 0.04"/></geometry>
      <material name="orange"><color rgba="0.9 0.5 0.1 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.05" length="0.06"/></geometry>
      <material name="orange"><color rgba="0.9 0.5 0.1 1"/></material>
    </visual>
  </link>
  <joint name="end_effector_joint" type="fixed">
    <parent link="link2"/>
    <child link="end_effector"/>
    <origin xyz="0.9680851063829787 0 0" rpy="0 0 0"/>
  </joint>
  <link name="end_effector">
    <visual>
      <geometry><sphere radius="0.04"/></geometry>
      <material name="red"><color rgba="0.8 0.1 0.1 1"/></material>
    </visual>
  </link>
</robot>
