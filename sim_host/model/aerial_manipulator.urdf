<?xml version="1.0"?>
<!-- The seed's aerial manipulator: a Typhoon H480 hexarotor body (PX4 typhoon_h480 numbers)
     with its gimbal replaced by a 3-joint arm and a two-finger gripper.
     Frames: base is body FLU (x forward, y left, z up); lengths in m, masses in kg, inertia in kg*m^2. -->
<robot name="aerial_manipulator">
  <material name="body"><color rgba="0.15 0.15 0.18 1"/></material>
  <material name="arm"><color rgba="0.85 0.45 0.1 1"/></material>
  <material name="finger"><color rgba="0.2 0.5 0.9 1"/></material>
  <material name="rotor"><color rgba="0.6 0.6 0.6 0.5"/></material>

  <link name="base_link">
    <inertial>
      <origin xyz="0.001005 0 -0.0090035"/>
      <mass value="2.02"/>
      <inertia ixx="0.011" ixy="0" ixz="0" iyy="0.015" iyz="0" izz="0.021"/>
    </inertial>
    <visual><geometry><box size="0.30 0.30 0.08"/></geometry><material name="body"/></visual>
    <collision><geometry><box size="0.30 0.30 0.08"/></geometry></collision>
  </link>

  <!-- Rotors: thrust along body z at these positions; spin (seen from above) in the link name's comment.
       Visual only (the base mass includes them); sim_host/vehicle.py holds the same numbers. -->
  <link name="rotor_0"><!-- spins cw -->
    <inertial><mass value="0.0001"/><inertia ixx="1e-8" ixy="0" ixz="0" iyy="1e-8" iyz="0" izz="1e-8"/></inertial>
    <visual><geometry><cylinder radius="0.128" length="0.005"/></geometry><material name="rotor"/></visual>
  </link>
  <joint name="rotor_0_mount" type="fixed">
    <parent link="base_link"/><child link="rotor_0"/><origin xyz="-0.2094 0.1228 0.0822"/>
  </joint>
  <link name="rotor_1"><!-- spins ccw -->
    <inertial><mass value="0.0001"/><inertia ixx="1e-8" ixy="0" ixz="0" iyy="1e-8" iyz="0" izz="1e-8"/></inertial>
    <visual><geometry><cylinder radius="0.128" length="0.005"/></geometry><material name="rotor"/></visual>
  </link>
  <joint name="rotor_1_mount" type="fixed">
    <parent link="base_link"/><child link="rotor_1"/><origin xyz="0.2114 -0.1198 0.0822"/>
  </joint>
  <link name="rotor_2"><!-- spins ccw -->
    <inertial><mass value="0.0001"/><inertia ixx="1e-8" ixy="0" ixz="0" iyy="1e-8" iyz="0" izz="1e-8"/></inertial>
    <visual><geometry><cylinder radius="0.128" length="0.005"/></geometry><material name="rotor"/></visual>
  </link>
  <joint name="rotor_2_mount" type="fixed">
    <parent link="base_link"/><child link="rotor_2"/><origin xyz="-0.2094 -0.1228 0.0822"/>
  </joint>
  <link name="rotor_3"><!-- spins cw -->
    <inertial><mass value="0.0001"/><inertia ixx="1e-8" ixy="0" ixz="0" iyy="1e-8" iyz="0" izz="1e-8"/></inertial>
    <visual><geometry><cylinder radius="0.128" length="0.005"/></geometry><material name="rotor"/></visual>
  </link>
  <joint name="rotor_3_mount" type="fixed">
    <parent link="base_link"/><child link="rotor_3"/><origin xyz="0.2114 0.1198 0.0822"/>
  </joint>
  <link name="rotor_4"><!-- spins ccw -->
    <inertial><mass value="0.0001"/><inertia ixx="1e-8" ixy="0" ixz="0" iyy="1e-8" iyz="0" izz="1e-8"/></inertial>
    <visual><geometry><cylinder radius="0.128" length="0.005"/></geometry><material name="rotor"/></visual>
  </link>
  <joint name="rotor_4_mount" type="fixed">
    <parent link="base_link"/><child link="rotor_4"/><origin xyz="-0.0019 0.2427 0.0822"/>
  </joint>
  <link name="rotor_5"><!-- spins cw -->
    <inertial><mass value="0.0001"/><inertia ixx="1e-8" ixy="0" ixz="0" iyy="1e-8" iyz="0" izz="1e-8"/></inertial>
    <visual><geometry><cylinder radius="0.128" length="0.005"/></geometry><material name="rotor"/></visual>
  </link>
  <joint name="rotor_5_mount" type="fixed">
    <parent link="base_link"/><child link="rotor_5"/><origin xyz="-0.0019 -0.2427 0.0822"/>
  </joint>

  <!-- Landing legs: feet 0.29 m below the base (the H480's own gear, 0.21 m, is for its camera
       gimbal); the arm, stowed for landing (sim_host/safety.py), stays clear of the ground above them. -->
  <link name="leg_left">
    <inertial><origin xyz="0 0 -0.14"/><mass value="0.1"/>
      <inertia ixx="7.5e-4" ixy="0" ixz="0" iyy="7.5e-4" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 -0.14"/><geometry><box size="0.25 0.02 0.30"/></geometry>
      <material name="body"/></visual>
    <collision><origin xyz="0 0 -0.28"/><geometry><box size="0.25 0.03 0.02"/></geometry></collision>
  </link>
  <joint name="leg_left_mount" type="fixed">
    <parent link="base_link"/><child link="leg_left"/><origin xyz="0 0.13 0"/>
  </joint>

  <link name="leg_right">
    <inertial><origin xyz="0 0 -0.14"/><mass value="0.1"/>
      <inertia ixx="7.5e-4" ixy="0" ixz="0" iyy="7.5e-4" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 -0.14"/><geometry><box size="0.25 0.02 0.30"/></geometry>
      <material name="body"/></visual>
    <collision><origin xyz="0 0 -0.28"/><geometry><box size="0.25 0.03 0.02"/></geometry></collision>
  </link>
  <joint name="leg_right_mount" type="fixed">
    <parent link="base_link"/><child link="leg_right"/><origin xyz="0 -0.13 0"/>
  </joint>

  <!-- Arm: yaw about body z ("vertical arm"), pitch about x ("horizontal arm"), wrist about -y ("pinza"). -->
  <link name="arm_yaw_link">
    <inertial><origin xyz="0 0 -0.03"/><mass value="0.15"/>
      <inertia ixx="6e-5" ixy="0" ixz="0" iyy="6e-5" iyz="0" izz="3e-5"/></inertial>
    <visual><origin xyz="0 0 -0.03"/><geometry><cylinder radius="0.02" length="0.06"/></geometry>
      <material name="arm"/></visual>
  </link>
  <joint name="arm_yaw" type="continuous">
    <parent link="base_link"/><child link="arm_yaw_link"/><origin xyz="0 0 -0.10"/>
    <axis xyz="0 0 1"/><limit effort="2.0" velocity="3.0"/><dynamics damping="0.01"/>
  </joint>

  <link name="arm_upper_link">
    <inertial><origin xyz="0 0 -0.06"/><mass value="0.15"/>
      <inertia ixx="1.9e-4" ixy="0" ixz="0" iyy="1.9e-4" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 -0.06"/><geometry><box size="0.02 0.02 0.12"/></geometry>
      <material name="arm"/></visual>
    <collision><origin xyz="0 0 -0.06"/><geometry><box size="0.02 0.02 0.12"/></geometry></collision>
  </link>
  <joint name="arm_pitch" type="revolute">
    <parent link="arm_yaw_link"/><child link="arm_upper_link"/><origin xyz="0 0 -0.06"/>
    <axis xyz="1 0 0"/><limit lower="-0.785" upper="0.785" effort="2.0" velocity="3.0"/>
    <dynamics damping="0.01"/>
  </joint>

  <link name="gripper_base_link">
    <inertial><origin xyz="0 0 -0.015"/><mass value="0.08"/>
      <inertia ixx="2e-5" ixy="0" ixz="0" iyy="2e-5" iyz="0" izz="2e-5"/></inertial>
    <visual><origin xyz="0 0 -0.015"/><geometry><box size="0.03 0.08 0.03"/></geometry>
      <material name="arm"/></visual>
    <collision><origin xyz="0 0 -0.015"/><geometry><box size="0.03 0.08 0.03"/></geometry></collision>
  </link>
  <joint name="wrist" type="revolute">
    <parent link="arm_upper_link"/><child link="gripper_base_link"/><origin xyz="0 0 -0.12"/>
    <axis xyz="0 -1 0"/><limit lower="-1.05" upper="2.09" effort="1.0" velocity="3.0"/>
    <dynamics damping="0.005"/>
  </joint>

  <!-- Fingers slide along gripper y; opening between the pads = 2 * finger joint + 0.01 m. -->
  <link name="finger_left_link">
    <inertial><origin xyz="0 0 -0.03"/><mass value="0.01"/>
      <inertia ixx="3e-6" ixy="0" ixz="0" iyy="3e-6" iyz="0" izz="1e-6"/></inertial>
    <visual><origin xyz="0 0.005 -0.03"/><geometry><box size="0.02 0.01 0.05"/></geometry>
      <material name="finger"/></visual>
    <collision><origin xyz="0 0.005 -0.03"/><geometry><box size="0.02 0.01 0.05"/></geometry></collision>
  </link>
  <joint name="finger_left" type="prismatic">
    <parent link="gripper_base_link"/><child link="finger_left_link"/><origin xyz="0 0.005 -0.03"/>
    <axis xyz="0 1 0"/><limit lower="0" upper="0.035" effort="10" velocity="0.2"/>
  </joint>

  <link name="finger_right_link">
    <inertial><origin xyz="0 0 -0.03"/><mass value="0.01"/>
      <inertia ixx="3e-6" ixy="0" ixz="0" iyy="3e-6" iyz="0" izz="1e-6"/></inertial>
    <visual><origin xyz="0 -0.005 -0.03"/><geometry><box size="0.02 0.01 0.05"/></geometry>
      <material name="finger"/></visual>
    <collision><origin xyz="0 -0.005 -0.03"/><geometry><box size="0.02 0.01 0.05"/></geometry></collision>
  </link>
  <joint name="finger_right" type="prismatic">
    <parent link="gripper_base_link"/><child link="finger_right_link"/><origin xyz="0 -0.005 -0.03"/>
    <axis xyz="0 -1 0"/><limit lower="0" upper="0.035" effort="10" velocity="0.2"/>
  </joint>
</robot>
