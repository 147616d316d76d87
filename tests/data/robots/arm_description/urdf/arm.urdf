<?xml version="1.0"?>
<!-- A small test arm for `hdma robot`: package:// and relative mesh paths, collision origins
     with rotations, mesh scales (millimetres, non-uniform), primitives, several collision
     elements in one link, and a link without collision geometry. -->
<robot name="test_arm">
  <material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>
  <link name="base">
    <inertial>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.01"/>
    </inertial>
    <visual>
      <geometry><box size="0.2 0.15 0.04"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.02" rpy="0 0 0"/>
      <geometry><box size="0.2 0.15 0.04"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <geometry><cylinder radius="0.04" length="0.04"/></geometry>
    </collision>
  </link>
  <joint name="shoulder" type="revolute">
    <parent link="base"/>
    <child link="upper"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="10" velocity="1"/>
  </joint>
  <link name="upper">
    <inertial>
      <origin xyz="0 0 0.06" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0.001" ixy="0" ixz="0" iyy="0.001" iyz="0" izz="0.0005"/>
    </inertial>
    <visual>
      <geometry><mesh filename="package://arm_description/meshes/link1.stl" scale="0.001 0.001 0.001"/></geometry>
    </visual>
    <collision>
      <!-- the tube is 120 mm along its z; here it stands tilted by 0.3 rad about x -->
      <origin xyz="0 0 0.0" rpy="0.3 0 0"/>
      <geometry><mesh filename="package://arm_description/meshes/link1.stl" scale="0.001 0.001 0.001"/></geometry>
    </collision>
  </link>
  <joint name="elbow" type="revolute">
    <parent link="upper"/>
    <child link="fore"/>
    <origin xyz="0 -0.035 0.115" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-2" upper="2" effort="10" velocity="1"/>
  </joint>
  <link name="fore">
    <inertial>
      <origin xyz="0.05 0 0" rpy="0 0.2 0"/>
      <mass value="0.3"/>
      <inertia ixx="0.0004" ixy="0" ixz="0" iyy="0.0006" iyz="0" izz="0.0005"/>
    </inertial>
    <visual>
      <geometry><mesh filename="../meshes/link2_visual.obj" scale="1 2 1"/></geometry>
    </visual>
    <collision>
      <origin xyz="0.01 0 0" rpy="0 0 1.5707963"/>
      <geometry><mesh filename="../meshes/link2.obj" scale="1 2 1"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0.1 0.03" rpy="0 0 0"/>
      <geometry><sphere radius="0.025"/></geometry>
    </collision>
  </link>
  <joint name="tool_mount" type="fixed">
    <parent link="fore"/>
    <child link="tool"/>
    <origin xyz="0 0.12 0.03" rpy="0 0 0"/>
  </joint>
  <link name="tool"/>
  <joint name="slider" type="prismatic">
    <parent link="base"/>
    <child link="carriage"/>
    <origin xyz="0.08 0 0.04" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-0.05" upper="0.05" effort="10" velocity="1"/>
  </joint>
  <link name="carriage">
    <inertial>
      <mass value="0.1"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0.01" rpy="0 1.5707963 0"/>
      <geometry><cylinder radius="0.01" length="0.03"/></geometry>
    </collision>
  </link>
</robot>
