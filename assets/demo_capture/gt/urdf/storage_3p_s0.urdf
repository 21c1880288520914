<?xml version="1.0"?>
<robot name="storage_3p_s0">
  <mujoco>
    <compiler meshdir="meshes/" strippath="true" discardvisual="false" fusestatic="false" balanceinertia="false" angle="radian" />
  </mujoco>
  <link name="base">
    <inertial>
      <origin xyz="-0.000406323672 0.0524908739 0.181824979" rpy="-0.109055943 -4.4408921e-16 0.017206504" />
      <mass value="20.3794067" />
      <inertia ixx="0.803931758" iyy="1.29002698" izz="1.01517581" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual name="base_visual">
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <mesh filename="meshes/base_visual.obj" />
      </geometry>
      <material name="base_material">
        <color rgba="0.403 0.441675883 0.62 1" />
      </material>
    </visual>
    <collision name="base_collision_0">
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <mesh filename="meshes/base_collision_0.obj" />
      </geometry>
    </collision>
  </link>
  <link name="drawer_0">
    <inertial>
      <origin xyz="-0.00229563371 -0.0160609622 -0.0237590797" rpy="-0.192304587 1.24045934e-07 0.0172064489" />
      <mass value="4.5326543" />
      <inertia ixx="0.133577628" iyy="0.0983453663" izz="0.12481981" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual name="drawer_0_visual">
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <mesh filename="meshes/drawer_0_visual.obj" />
      </geometry>
      <material name="drawer_0_material">
        <color rgba="0.653015699 0.8755 0.45569775 1" />
      </material>
    </visual>
    <collision name="drawer_0_collision_0">
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <mesh filename="meshes/drawer_0_collision_0.obj" />
      </geometry>
    </collision>
  </link>
  <link name="door_1">
    <inertial>
      <origin xyz="-0.147853505 0.00675714134 -1.46284661e-10" rpy="-5.58216405e-10 3.21964344e-09 0.0265184696" />
      <mass value="1.33138898" />
      <inertia ixx="0.0153149999" iyy="0.0247358452" izz="0.00957782869" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual name="door_1_visual">
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <mesh filename="meshes/door_1_visual.obj" />
      </geometry>
      <material name="door_1_material">
        <color rgba="0.781 0.305371 0.667715641 1" />
      </material>
    </visual>
    <collision name="door_1_collision_0">
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <mesh filename="meshes/door_1_collision_0.obj" />
      </geometry>
    </collision>
  </link>
  <joint name="joint_drawer_0" type="prismatic">
    <parent link="base" />
    <child link="drawer_0" />
    <origin xyz="-0.145402373 -0.0275936035 0.260208908" rpy="0 0 0" />
    <axis xyz="0.017205655 -0.999851972 0" />
    <limit lower="0" upper="0.283175343" effort="20" velocity="0.5" />
    <dynamics damping="9.0653086" friction="0.889306774" />
  </joint>
  <joint name="joint_door_1" type="revolute">
    <parent link="base" />
    <child link="door_1" />
    <origin xyz="0.298493589 -0.180421389 0.260208908" rpy="0 0 0" />
    <axis xyz="0 0 1" />
    <limit lower="0" upper="1.8171341" effort="5" velocity="2" />
    <dynamics damping="0.0774873174" friction="0.0386623859" />
  </joint>
</robot>
