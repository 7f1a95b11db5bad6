<?xml version="1.0"?>
<!--
  UR5 (CB3) for forearm_push, written from the published parameters of the ROS 2
  ur_description chain (see /work/shared/REFERENCE.md):
    base_link -> base_link_inertia (rpy 0 0 pi) -> 6 revolute joints (axes 0 0 1)
    -> wrist_3_link -> flange -> tool0.
  Kinematics: standard DH d1 = 0.089159, a2 = -0.425, a3 = -0.39225, d4 = 0.10915,
  d5 = 0.09465, d6 = 0.0823 (m), laid out as joint origins below. pi and pi/2 are written
  to full double precision so the closed-form IK reproduces this chain to ~1e-15.
  tool0: z points out of the flange; at zero angles tool0 = (0.81725, 0.19145, -0.00549).
  Masses are the published link masses (the base's 4 kg is ur_description's value).
  Inertias and geometry are NOT published data: each link is approximated by one uniform
  solid cylinder (its collision shape); the kinematic model ignores them.
-->
<robot name="ur5">
  <material name="grey">
    <color rgba="0.6 0.6 0.6 1.0"/>
  </material>
  <material name="blue">
    <color rgba="0.2 0.4 0.8 1.0"/>
  </material>

  <link name="base_link"/>

  <link name="base_link_inertia">
    <inertial>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.008325" ixy="0" ixz="0" iyy="0.008325" iyz="0" izz="0.01125"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.075" length="0.09"/>
      </geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.045" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.075" length="0.09"/>
      </geometry>
    </collision>
  </link>

  <link name="shoulder_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="3.7"/>
      <inertia ixx="0.0102675" ixy="0" ixz="0" iyy="0.0102675" iyz="0" izz="0.00666"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.06" length="0.15"/>
      </geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.06" length="0.15"/>
      </geometry>
    </collision>
  </link>

  <!-- Upper arm tube: from the shoulder to the elbow (x from 0 to -0.425), 0.13585 m along
       the joint axis (the UR5 shoulder offset). -->
  <link name="upper_arm_link">
    <inertial>
      <origin xyz="-0.2125 0 0.13585" rpy="0 1.5707963267948966 0"/>
      <mass value="8.393"/>
      <inertia ixx="0.132451" ixy="0" ixz="0" iyy="0.132451" iyz="0" izz="0.012237"/>
    </inertial>
    <visual>
      <origin xyz="-0.2125 0 0.13585" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.054" length="0.425"/>
      </geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="-0.2125 0 0.13585" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.054" length="0.425"/>
      </geometry>
    </collision>
  </link>

  <!-- Forearm tube (the pusher): elbow to wrist 1 (x from 0 to -0.39225), radius 0.04,
       0.01615 m along the joint axis (shoulder offset minus elbow offset). -->
  <link name="forearm_link">
    <inertial>
      <origin xyz="-0.196125 0 0.01615" rpy="0 1.5707963267948966 0"/>
      <mass value="2.33"/>
      <inertia ixx="0.0308065" ixy="0" ixz="0" iyy="0.0308065" iyz="0" izz="0.001864"/>
    </inertial>
    <visual>
      <origin xyz="-0.196125 0 0.01615" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.04" length="0.39225"/>
      </geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="-0.196125 0 0.01615" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.04" length="0.39225"/>
      </geometry>
    </collision>
  </link>

  <link name="wrist_1_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.219"/>
      <inertia ixx="0.00207992" ixy="0" ixz="0" iyy="0.00207992" iyz="0" izz="0.00123424"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.045" length="0.12"/>
      </geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.045" length="0.12"/>
      </geometry>
    </collision>
  </link>

  <link name="wrist_2_link">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.219"/>
      <inertia ixx="0.00207992" ixy="0" ixz="0" iyy="0.00207992" iyz="0" izz="0.00123424"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.045" length="0.12"/>
      </geometry>
      <material name="blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.045" length="0.12"/>
      </geometry>
    </collision>
  </link>

  <!-- Flange disk, just behind the tool face (wrist_3_link's origin is on the face). -->
  <link name="wrist_3_link">
    <inertial>
      <origin xyz="0 0 -0.01" rpy="0 0 0"/>
      <mass value="0.1879"/>
      <inertia ixx="7.23219e-05" ixy="0" ixz="0" iyy="7.23219e-05" iyz="0" izz="0.000132117"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.01" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.0375" length="0.02"/>
      </geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.01" rpy="0 0 0"/>
      <geometry>
        <cylinder radius="0.0375" length="0.02"/>
      </geometry>
    </collision>
  </link>

  <link name="flange"/>
  <link name="tool0"/>

  <!-- The ROS 2 description hangs the arm off base_link_inertia, turned pi about z, so in
       base_link the arm at zero angles reaches along +x. -->
  <joint name="base_link-base_link_inertia" type="fixed">
    <parent link="base_link"/>
    <child link="base_link_inertia"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>

  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link_inertia"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.089159" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.141592653589793"/>
  </joint>

  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="150.0" velocity="3.141592653589793"/>
  </joint>

  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.425 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <!-- +-pi: the forearm would hit the upper arm beyond it. -->
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150.0" velocity="3.141592653589793"/>
  </joint>

  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.39225 0 0.10915" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
  </joint>

  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.09465 0" rpy="1.5707963267948966 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
  </joint>

  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0.0823 0" rpy="1.5707963267948966 3.141592653589793 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="28.0" velocity="3.141592653589793"/>
  </joint>

  <!-- ROS-Industrial frames: flange has x out of the tool face, tool0 has z out of it. -->
  <joint name="wrist_3-flange" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 -1.5707963267948966 -1.5707963267948966"/>
  </joint>

  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 1.5707963267948966"/>
  </joint>
</robot>
