<?xml version="1.0"?>
<!-- kflog box1: open-top box 0.14 x 0.18 x 0.08 m (x depth, away from the robot), wall 0.008 m.
     Frame: origin at the centre of the bottom, on the table; x away from the robot, z up.
     Lid: revolute joint 'lid_hinge' on the back top edge (x = 0.07, z = 0.08), axis +y:
     q = 0 closed, q > 0 lifts the front edge. The lid overhangs the front wall by 0.012 m
     (the front lip). -->
<robot name="box1">
  <material name="body"><color rgba="0.2 0.45 0.75 1"/></material>
  <material name="lid"><color rgba="0.35 0.6 0.9 1"/></material>
  <link name="base">
    <inertial><origin xyz="0.0000 0.0000 0.0400"/><mass value="1.0"/><inertia ixx="0.003233" ixy="0" ixz="0" iyy="0.002167" iyz="0" izz="0.004333"/></inertial>
    <visual><origin xyz="0.0000 0.0000 0.0040"/><geometry><box size="0.1400 0.1800 0.0080"/></geometry><material name="body"/></visual>
    <collision><origin xyz="0.0000 0.0000 0.0040"/><geometry><box size="0.1400 0.1800 0.0080"/></geometry></collision>
    <visual><origin xyz="0.0660 0.0000 0.0400"/><geometry><box size="0.0080 0.1800 0.0800"/></geometry><material name="body"/></visual>
    <collision><origin xyz="0.0660 0.0000 0.0400"/><geometry><box size="0.0080 0.1800 0.0800"/></geometry></collision>
    <visual><origin xyz="-0.0660 0.0000 0.0400"/><geometry><box size="0.0080 0.1800 0.0800"/></geometry><material name="body"/></visual>
    <collision><origin xyz="-0.0660 0.0000 0.0400"/><geometry><box size="0.0080 0.1800 0.0800"/></geometry></collision>
    <visual><origin xyz="0.0000 0.0860 0.0400"/><geometry><box size="0.1400 0.0080 0.0800"/></geometry><material name="body"/></visual>
    <collision><origin xyz="0.0000 0.0860 0.0400"/><geometry><box size="0.1400 0.0080 0.0800"/></geometry></collision>
    <visual><origin xyz="0.0000 -0.0860 0.0400"/><geometry><box size="0.1400 0.0080 0.0800"/></geometry><material name="body"/></visual>
    <collision><origin xyz="0.0000 -0.0860 0.0400"/><geometry><box size="0.1400 0.0080 0.0800"/></geometry></collision>
  </link>
  <link name="lid">
    <inertial><origin xyz="-0.0760 0.0000 0.0040"/><mass value="0.15"/><inertia ixx="0.000406" ixy="0" ixz="0" iyy="0.000290" iyz="0" izz="0.000694"/></inertial>
    <visual><origin xyz="-0.0760 0.0000 0.0040"/><geometry><box size="0.1520 0.1800 0.0080"/></geometry><material name="lid"/></visual>
    <collision><origin xyz="-0.0760 0.0000 0.0040"/><geometry><box size="0.1520 0.1800 0.0080"/></geometry></collision>
  </link>
  <joint name="lid_hinge" type="revolute">
    <parent link="base"/><child link="lid"/>
    <origin xyz="0.0700 0 0.0800"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="2.0" effort="10" velocity="5"/>
    <dynamics damping="0.02" friction="0.0"/>
  </joint>
</robot>
