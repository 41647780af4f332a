<?xml version="1.0"?>
<!-- kflog box2: open-top box 0.2 x 0.26 x 0.12 m (x depth, away from the robot), wall 0.01 m.
     Frame: origin at the centre of the bottom, on the table; x away from the robot, z up.
     Lid: revolute joint 'lid_hinge' on the back top edge (x = 0.1, z = 0.12), axis +y:
     q = 0 closed, q > 0 lifts the front edge. The lid overhangs the front wall by 0.035 m
     (the front lip). -->
<robot name="box2">
  <material name="body"><color rgba="0.75 0.35 0.2 1"/></material>
  <material name="lid"><color rgba="0.9 0.55 0.3 1"/></material>
  <link name="base">
    <inertial><origin xyz="0.0000 0.0000 0.0600"/><mass value="1.0"/><inertia ixx="0.006833" ixy="0" ixz="0" iyy="0.004533" iyz="0" izz="0.008967"/></inertial>
    <visual><origin xyz="0.0000 0.0000 0.0050"/><geometry><box size="0.2000 0.2600 0.0100"/></geometry><material name="body"/></visual>
    <collision><origin xyz="0.0000 0.0000 0.0050"/><geometry><box size="0.2000 0.2600 0.0100"/></geometry></collision>
    <visual><origin xyz="0.0950 0.0000 0.0600"/><geometry><box size="0.0100 0.2600 0.1200"/></geometry><material name="body"/></visual>
    <collision><origin xyz="0.0950 0.0000 0.0600"/><geometry><box size="0.0100 0.2600 0.1200"/></geometry></collision>
    <visual><origin xyz="-0.0950 0.0000 0.0600"/><geometry><box size="0.0100 0.2600 0.1200"/></geometry><material name="body"/></visual>
    <collision><origin xyz="-0.0950 0.0000 0.0600"/><geometry><box size="0.0100 0.2600 0.1200"/></geometry></collision>
    <visual><origin xyz="0.0000 0.1250 0.0600"/><geometry><box size="0.2000 0.0100 0.1200"/></geometry><material name="body"/></visual>
    <collision><origin xyz="0.0000 0.1250 0.0600"/><geometry><box size="0.2000 0.0100 0.1200"/></geometry></collision>
    <visual><origin xyz="0.0000 -0.1250 0.0600"/><geometry><box size="0.2000 0.0100 0.1200"/></geometry><material name="body"/></visual>
    <collision><origin xyz="0.0000 -0.1250 0.0600"/><geometry><box size="0.2000 0.0100 0.1200"/></geometry></collision>
  </link>
  <link name="lid">
    <inertial><origin xyz="-0.1175 0.0000 0.0050"/><mass value="0.2"/><inertia ixx="0.001128" ixy="0" ixz="0" iyy="0.000922" iyz="0" izz="0.002047"/></inertial>
    <visual><origin xyz="-0.1175 0.0000 0.0050"/><geometry><box size="0.2350 0.2600 0.0100"/></geometry><material name="lid"/></visual>
    <collision><origin xyz="-0.1175 0.0000 0.0050"/><geometry><box size="0.2350 0.2600 0.0100"/></geometry></collision>
  </link>
  <joint name="lid_hinge" type="revolute">
    <parent link="base"/><child link="lid"/>
    <origin xyz="0.1000 0 0.1200"/><axis xyz="0 1 0"/>
    <limit lower="0" upper="2.0" effort="10" velocity="5"/>
    <dynamics damping="0.02" friction="0.0"/>
  </joint>
</robot>
