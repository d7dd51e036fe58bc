<?xml version="1.0"?>
<!-- A Franka-hand-like parallel-jaw gripper written for nerfgrasp.
     Frame: the hand origin is at the palm's base; the approach axis is +z; the fingers slide along
     ±x (the grasp's closing axis b); the tool centre point is 0.105 m along +z.
     Each finger joint value q is the distance of its pad from the centre line (0 = closed), so the
     opening is 2q, at most 0.14 m. -->
<robot name="parallel_jaw_14cm">
  <material name="hand_grey"><color rgba="0.82 0.82 0.84 1"/></material>
  <material name="pad_dark"><color rgba="0.15 0.15 0.17 1"/></material>

  <link name="hand">
    <inertial>
      <origin xyz="0 0 0.03"/>
      <mass value="0.73"/>
      <inertia ixx="0.0025" ixy="0" ixz="0" iyy="0.0004" iyz="0" izz="0.0025"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.03"/>
      <geometry><box size="0.2 0.06 0.06"/></geometry>
      <material name="hand_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.03"/>
      <geometry><box size="0.2 0.06 0.06"/></geometry>
    </collision>
  </link>

  <link name="left_finger">
    <inertial>
      <origin xyz="0.006 0 0.026"/>
      <mass value="0.15"/>
      <inertia ixx="3.5e-5" ixy="0" ixz="0" iyy="3.5e-5" iyz="0" izz="7e-6"/>
    </inertial>
    <visual>
      <origin xyz="0.006 0 0.026"/>
      <geometry><box size="0.012 0.02 0.052"/></geometry>
      <material name="pad_dark"/>
    </visual>
    <collision>
      <origin xyz="0.006 0 0.026"/>
      <geometry><box size="0.012 0.02 0.052"/></geometry>
    </collision>
  </link>

  <link name="right_finger">
    <inertial>
      <origin xyz="-0.006 0 0.026"/>
      <mass value="0.15"/>
      <inertia ixx="3.5e-5" ixy="0" ixz="0" iyy="3.5e-5" iyz="0" izz="7e-6"/>
    </inertial>
    <visual>
      <origin xyz="-0.006 0 0.026"/>
      <geometry><box size="0.012 0.02 0.052"/></geometry>
      <material name="pad_dark"/>
    </visual>
    <collision>
      <origin xyz="-0.006 0 0.026"/>
      <geometry><box size="0.012 0.02 0.052"/></geometry>
    </collision>
  </link>

  <link name="tcp"/>

  <joint name="left_finger_joint" type="prismatic">
    <parent link="hand"/>
    <child link="left_finger"/>
    <origin xyz="0 0 0.06" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0.0" upper="0.07" effort="20" velocity="0.2"/>
  </joint>

  <joint name="right_finger_joint" type="prismatic">
    <parent link="hand"/>
    <child link="right_finger"/>
    <origin xyz="0 0 0.06" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0.0" upper="0.07" effort="20" velocity="0.2"/>
  </joint>

  <joint name="tcp_joint" type="fixed">
    <parent link="hand"/>
    <child link="tcp"/>
    <origin xyz="0 0 0.105" rpy="0 0 0"/>
  </joint>
</robot>
