<?xml version="1.0"?>
<!-- A planar arm with three revolute joints about world z (links 0.30, 0.25, 0.15 m), for
     tasks/planar_3r_urdf.yaml: any arm works from its URDF with robot.urdf. -->
<robot name="planar_3r">
  <link name="base">
    <visual><geometry><cylinder radius="0.05" length="0.1"/></geometry><origin xyz="0 0 0.05"/></visual>
  </link>
  <link name="link1">
    <inertial><mass value="2.0"/><origin xyz="0.15 0 0"/><inertia ixx="0.002" iyy="0.015" izz="0.015" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><box size="0.30 0.04 0.04"/></geometry><origin xyz="0.15 0 0"/></visual>
  </link>
  <link name="link2">
    <inertial><mass value="1.5"/><origin xyz="0.125 0 0"/><inertia ixx="0.001" iyy="0.008" izz="0.008" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><box size="0.25 0.035 0.035"/></geometry><origin xyz="0.125 0 0"/></visual>
  </link>
  <link name="link3">
    <inertial><mass value="0.8"/><origin xyz="0.075 0 0"/><inertia ixx="0.0005" iyy="0.002" izz="0.002" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><geometry><box size="0.15 0.03 0.03"/></geometry><origin xyz="0.075 0 0"/></visual>
  </link>
  <link name="tool"/>
  <joint name="joint1" type="revolute">
    <parent link="base"/><child link="link1"/><origin xyz="0 0 0.1"/><axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" velocity="2.0" effort="60"/>
  </joint>
  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/><origin xyz="0.30 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" velocity="2.0" effort="40"/>
  </joint>
  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/><origin xyz="0.25 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" velocity="2.0" effort="20"/>
  </joint>
  <joint name="tool_joint" type="fixed">
    <parent link="link3"/><child link="tool"/><origin xyz="0.15 0 0"/>
  </joint>
</robot>
