<?xml version="1.0"?>
<!-- Four-joint planar arm of section 5 of the paper: links 0.2 m, 1.57 kg each.
     Each link is a uniform rod: centre of mass at mid-length, I_zz = m L^2 / 12 = 5.233e-3 kg m^2
     (the printed 0.8 kg m^2 is implausible for a 0.2 m link; see docs/method.md).
     The arm moves in the horizontal x-y plane (no gravity); joints rotate about z.
     The base is at (0.1, -0.4) m in the world frame so that the circle, the surface and the crank
     (centre (0.2, 0) m, radius 0.2 m) all lie well inside the 0.8 m reach. -->
<robot name="planar_arm_4dof">
  <link name="world"/>
  <link name="base_link"/>
  <joint name="base_joint" type="fixed">
    <parent link="world"/>
    <child link="base_link"/>
    <origin xyz="0.1 -0.4 0" rpy="0 0 0"/>
  </joint>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0.0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="100.0" velocity="10.0"/>
    <dynamics damping="0.02" friction="0.0"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <mass value="1.57"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="5.233333e-03" iyz="0" izz="5.233333e-03"/>
    </inertial>
    <visual>
      <origin xyz="0.1 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.015" length="0.2"/></geometry>
    </visual>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="100.0" velocity="10.0"/>
    <dynamics damping="0.02" friction="0.0"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <mass value="1.57"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="5.233333e-03" iyz="0" izz="5.233333e-03"/>
    </inertial>
    <visual>
      <origin xyz="0.1 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.015" length="0.2"/></geometry>
    </visual>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="100.0" velocity="10.0"/>
    <dynamics damping="0.02" friction="0.0"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <mass value="1.57"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="5.233333e-03" iyz="0" izz="5.233333e-03"/>
    </inertial>
    <visual>
      <origin xyz="0.1 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.015" length="0.2"/></geometry>
    </visual>
  </link>
  <joint name="joint4" type="revolute">
    <parent link="link3"/>
    <child link="link4"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="100.0" velocity="10.0"/>
    <dynamics damping="0.02" friction="0.0"/>
  </joint>
  <link name="link4">
    <inertial>
      <origin xyz="0.1 0 0" rpy="0 0 0"/>
      <mass value="1.57"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="5.233333e-03" iyz="0" izz="5.233333e-03"/>
    </inertial>
    <visual>
      <origin xyz="0.1 0 0" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.015" length="0.2"/></geometry>
    </visual>
  </link>
  <joint name="tool_joint" type="fixed">
    <parent link="link4"/>
    <child link="tool"/>
    <origin xyz="0.2 0 0" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
</robot>
