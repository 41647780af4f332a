<?xml version="1.0"?>
<!-- kflog table: a 1.4 x 1.6 x 0.04 m slab whose top face is the world plane z = 0;
     the robot is mounted on it at the origin. -->
<robot name="table">
  <material name="table"><color rgba="0.82 0.82 0.78 1"/></material>
  <link name="base">
    <inertial><origin xyz="0.3000 0.0000 -0.0200"/><mass value="0.0"/><inertia ixx="0.000000" ixy="0" ixz="0" iyy="0.000000" iyz="0" izz="0.000000"/></inertial>
    <visual><origin xyz="0.3000 0.0000 -0.0200"/><geometry><box size="1.4000 1.6000 0.0400"/></geometry><material name="table"/></visual>
    <collision><origin xyz="0.3000 0.0000 -0.0200"/><geometry><box size="1.4000 1.6000 0.0400"/></geometry></collision>
  </link>
</robot>
