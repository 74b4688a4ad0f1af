<?xml version="1.0"?>
<!--
  A 3D human-like right arm, fixed at the shoulder. Frame: x forward, y left, z up; the arm hangs
  along -z at q = 0. Segment lengths, masses and inertias follow adult anthropometric tables
  (Winter, "Biomechanics and Motor Control of Human Movement": upper arm 0.30 m / 2.0 kg,
  forearm 0.27 m / 1.2 kg, hand 0.45 kg); segments are modelled as solid cylinders.
  The shoulder is three revolute axes in series (flexion, abduction, rotation) joined by two
  light gimbal links; the elbow is one axis. The task point is `hand_tip`, the palm centre.
-->
<robot name="arm">
  <link name="torso"/>

  <joint name="shoulder_flexion" type="revolute">
    <parent link="torso"/>
    <child link="shoulder_gimbal1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.0" upper="3.0" effort="60" velocity="10"/>
    <dynamics damping="1.0" friction="0"/>
  </joint>
  <link name="shoulder_gimbal1">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/>
    </inertial>
  </link>

  <joint name="shoulder_abduction" type="revolute">
    <parent link="shoulder_gimbal1"/>
    <child link="shoulder_gimbal2"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="-0.5" upper="2.5" effort="60" velocity="10"/>
    <dynamics damping="1.0" friction="0"/>
  </joint>
  <link name="shoulder_gimbal2">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/>
    </inertial>
  </link>

  <joint name="shoulder_rotation" type="revolute">
    <parent link="shoulder_gimbal2"/>
    <child link="upper_arm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" effort="30" velocity="10"/>
    <dynamics damping="1.0" friction="0"/>
  </joint>
  <!-- Solid cylinder r = 0.045 m, L = 0.30 m, COM at 0.436 L from the shoulder. -->
  <link name="upper_arm">
    <inertial>
      <origin xyz="0 0 -0.131" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.01601" ixy="0" ixz="0" iyy="0.01601" iyz="0" izz="0.002025"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.15" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.30"/></geometry>
    </visual>
  </link>

  <joint name="elbow_flexion" type="revolute">
    <parent link="upper_arm"/>
    <child link="forearm"/>
    <origin xyz="0 0 -0.30" rpy="0 0 0"/>
    <axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="2.6" effort="45" velocity="10"/>
    <dynamics damping="1.0" friction="0"/>
  </joint>
  <!-- Solid cylinder r = 0.035 m, L = 0.27 m, COM at 0.43 L from the elbow. -->
  <link name="forearm">
    <inertial>
      <origin xyz="0 0 -0.116" rpy="0 0 0"/>
      <mass value="1.2"/>
      <inertia ixx="0.007657" ixy="0" ixz="0" iyy="0.007657" iyz="0" izz="0.000735"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.135" rpy="0 0 0"/>
      <geometry><cylinder radius="0.035" length="0.27"/></geometry>
    </visual>
  </link>

  <joint name="wrist" type="fixed">
    <parent link="forearm"/>
    <child link="hand"/>
    <origin xyz="0 0 -0.27" rpy="0 0 0"/>
  </joint>
  <!-- Box 0.08 x 0.03 x 0.16 m, COM at 0.07 m from the wrist. -->
  <link name="hand">
    <inertial>
      <origin xyz="0 0 -0.07" rpy="0 0 0"/>
      <mass value="0.45"/>
      <inertia ixx="0.00099" ixy="0" ixz="0" iyy="0.00120" iyz="0" izz="0.000274"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.08" rpy="0 0 0"/>
      <geometry><box size="0.08 0.03 0.16"/></geometry>
    </visual>
  </link>

  <joint name="palm" type="fixed">
    <parent link="hand"/>
    <child link="hand_tip"/>
    <origin xyz="0 0 -0.08" rpy="0 0 0"/>
  </joint>
  <link name="hand_tip"/>
</robot>
