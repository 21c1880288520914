<?xml version="1.0"?>
<robot name="microwave_2p_s0">
  <mujoco>
    <compiler meshdir="meshes/" strippath="true" discardvisual="false" fusestatic="false" balanceinertia="false" angle="radian" />
  </mujoco>
  <link name="base">
    <inertial>
      <origin xyz="0.0671684 -0.0271933748 0.130661098" rpy="3.44714182e-08 -1.68694114e-08 -0.656191386" />
      <mass value="11.8750581" />
      <inertia ixx="0.201704067" iyy="0.365603791" izz="0.390200717" ixy="0" ixz="0" iyz="0" />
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
  <link name="door">
    <inertial>
      <origin xyz="0.151601146 -0.07855811 8.44083552e-11" rpy="6.82199797e-10 -1.98758832e-09 -0.554891706" />
      <mass value="1.20763819" />
      <inertia ixx="0.00560680613" iyy="0.0170455711" izz="0.0116145964" ixy="0" ixz="0" iyz="0" />
    </inertial>
    <visual name="door_visual">
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <mesh filename="meshes/door_visual.obj" />
      </geometry>
      <material name="door_material">
        <color rgba="0.653015699 0.8755 0.45569775 1" />
      </material>
    </visual>
    <collision name="door_collision_0">
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <mesh filename="meshes/door_collision_0.obj" />
      </geometry>
    </collision>
  </link>
  <joint name="joint_door" type="revolute">
    <parent link="base" />
    <child link="door" />
    <origin xyz="-0.295498262 -0.0411785839 0.130661102" rpy="0 0 0" />
    <axis xyz="0 0 -1" />
    <limit lower="0" upper="1.81597161" effort="5" velocity="2" />
    <dynamics damping="0.0936448467" friction="0.0404563812" />
  </joint>
</robot>
