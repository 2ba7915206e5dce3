<?xml version="1.0"?>
<!-- A B21-like round service robot: a cylindrical base (radius 0.3 m) driven by velocity
     commands, a laser scanner, a camera on a pan-tilt head and two grippers. Only the
     base collides; the sensors and grippers are visual/frame links on fixed joints. -->
<robot name="b21">
  <link name="base_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="100.0"/>
      <inertia ixx="12.3" ixy="0" ixz="0" iyy="12.3" iyz="0" izz="4.5"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.3" length="1.1"/></geometry>
      <material name="red"><color rgba="0.7 0.1 0.1 1"/></material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.3" length="1.1"/></geometry>
    </collision>
  </link>
  <link name="laser">
    <inertial><mass value="0.01"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><geometry><box size="0.08 0.08 0.06"/></geometry><material name="black"><color rgba="0 0 0 1"/></material></visual>
  </link>
  <joint name="laser_joint" type="fixed">
    <parent link="base_link"/><child link="laser"/>
    <origin xyz="0.26 0 -0.25" rpy="0 0 0"/>
  </joint>
  <link name="camera">
    <inertial><mass value="0.01"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><geometry><box size="0.1 0.2 0.08"/></geometry><material name="grey"><color rgba="0.3 0.3 0.3 1"/></material></visual>
  </link>
  <joint name="camera_joint" type="fixed">
    <parent link="base_link"/><child link="camera"/>
    <origin xyz="0.1 0 0.65" rpy="0 0.35 0"/>
  </joint>
  <link name="left_gripper">
    <inertial><mass value="0.01"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><geometry><box size="0.12 0.04 0.04"/></geometry><material name="grey"/></visual>
  </link>
  <joint name="left_gripper_joint" type="fixed">
    <parent link="base_link"/><child link="left_gripper"/>
    <origin xyz="0.2 0.2 0.35" rpy="0 0 0"/>
  </joint>
  <link name="right_gripper">
    <inertial><mass value="0.01"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><geometry><box size="0.12 0.04 0.04"/></geometry><material name="grey"/></visual>
  </link>
  <joint name="right_gripper_joint" type="fixed">
    <parent link="base_link"/><child link="right_gripper"/>
    <origin xyz="0.2 -0.2 0.35" rpy="0 0 0"/>
  </joint>
</robot>
