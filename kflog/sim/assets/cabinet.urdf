<?xml version="1.0"?>
<!-- kflog cabinet: 0.3 x 0.4 x 0.2 m with a drawer in its top 0.1 m.
     Frame: origin at the centre of the bottom, on the table; x away from the robot, z up.
     The drawer front is at x = -0.15; a bar handle (0.14 m wide, 0.015 m thick) stands
     0.045 m in front of it at z = 0.165. Joint 'drawer_slide' is prismatic along -x:
     q = 0 closed, q = 0.22 fully out. -->
<robot name="cabinet">
  <material name="wood"><color rgba="0.55 0.38 0.22 1"/></material>
  <material name="drawer"><color rgba="0.75 0.6 0.4 1"/></material>
  <material name="handle"><color rgba="0.2 0.2 0.2 1"/></material>
  <link name="base">
    <inertial><origin xyz="0.0000 0.0000 0.1000"/><mass value="5.0"/><inertia ixx="0.083333" ixy="0" ixz="0" iyy="0.054167" iyz="0" izz="0.104167"/></inertial>
    <visual><origin xyz="0.0000 0.0000 0.0500"/><geometry><box size="0.3000 0.4000 0.1000"/></geometry><material name="wood"/></visual>
    <collision><origin xyz="0.0000 0.0000 0.0500"/><geometry><box size="0.3000 0.4000 0.1000"/></geometry></collision>
    <visual><origin xyz="0.0060 0.0000 0.1940"/><geometry><box size="0.2880 0.4000 0.0120"/></geometry><material name="wood"/></visual>
    <collision><origin xyz="0.0060 0.0000 0.1940"/><geometry><box size="0.2880 0.4000 0.0120"/></geometry></collision>
    <visual><origin xyz="0.1440 0.0000 0.1500"/><geometry><box size="0.0120 0.4000 0.1000"/></geometry><material name="wood"/></visual>
    <collision><origin xyz="0.1440 0.0000 0.1500"/><geometry><box size="0.0120 0.4000 0.1000"/></geometry></collision>
    <visual><origin xyz="0.0000 0.1940 0.1500"/><geometry><box size="0.3000 0.0120 0.1000"/></geometry><material name="wood"/></visual>
    <collision><origin xyz="0.0000 0.1940 0.1500"/><geometry><box size="0.3000 0.0120 0.1000"/></geometry></collision>
    <visual><origin xyz="0.0000 -0.1940 0.1500"/><geometry><box size="0.3000 0.0120 0.1000"/></geometry><material name="wood"/></visual>
    <collision><origin xyz="0.0000 -0.1940 0.1500"/><geometry><box size="0.3000 0.0120 0.1000"/></geometry></collision>
  </link>
  <link name="drawer">
    <inertial><origin xyz="-0.0200 0.0000 0.1300"/><mass value="0.6"/><inertia ixx="0.005960" ixy="0" ixz="0" iyy="0.003560" iyz="0" izz="0.009160"/></inertial>
    <visual><origin xyz="-0.1440 0.0000 0.1440"/><geometry><box size="0.0120 0.3720 0.0840"/></geometry><material name="drawer"/></visual>
    <collision><origin xyz="-0.1440 0.0000 0.1440"/><geometry><box size="0.0120 0.3720 0.0840"/></geometry></collision>
    <visual><origin xyz="-0.0080 0.0000 0.1060"/><geometry><box size="0.2600 0.3400 0.0080"/></geometry><material name="drawer"/></visual>
    <collision><origin xyz="-0.0080 0.0000 0.1060"/><geometry><box size="0.2600 0.3400 0.0080"/></geometry></collision>
    <visual><origin xyz="-0.0080 0.1700 0.1300"/><geometry><box size="0.2600 0.0080 0.0500"/></geometry><material name="drawer"/></visual>
    <collision><origin xyz="-0.0080 0.1700 0.1300"/><geometry><box size="0.2600 0.0080 0.0500"/></geometry></collision>
    <visual><origin xyz="-0.0080 -0.1700 0.1300"/><geometry><box size="0.2600 0.0080 0.0500"/></geometry><material name="drawer"/></visual>
    <collision><origin xyz="-0.0080 -0.1700 0.1300"/><geometry><box size="0.2600 0.0080 0.0500"/></geometry></collision>
    <visual><origin xyz="0.1220 0.0000 0.1300"/><geometry><box size="0.0080 0.3400 0.0500"/></geometry><material name="drawer"/></visual>
    <collision><origin xyz="0.1220 0.0000 0.1300"/><geometry><box size="0.0080 0.3400 0.0500"/></geometry></collision>
    <visual><origin xyz="-0.1725 0.0625 0.1650"/><geometry><box size="0.0450 0.0150 0.0150"/></geometry><material name="handle"/></visual>
    <collision><origin xyz="-0.1725 0.0625 0.1650"/><geometry><box size="0.0450 0.0150 0.0150"/></geometry></collision>
    <visual><origin xyz="-0.1725 -0.0625 0.1650"/><geometry><box size="0.0450 0.0150 0.0150"/></geometry><material name="handle"/></visual>
    <collision><origin xyz="-0.1725 -0.0625 0.1650"/><geometry><box size="0.0450 0.0150 0.0150"/></geometry></collision>
    <visual><origin xyz="-0.2025 0.0000 0.1650"/><geometry><box size="0.0150 0.1400 0.0150"/></geometry><material name="handle"/></visual>
    <collision><origin xyz="-0.2025 0.0000 0.1650"/><geometry><box size="0.0150 0.1400 0.0150"/></geometry></collision>
  </link>
  <joint name="drawer_slide" type="prismatic">
    <parent link="base"/><child link="drawer"/>
    <origin xyz="0 0 0"/><axis xyz="-1 0 0"/>
    <limit lower="0" upper="0.22" effort="50" velocity="1"/>
    <dynamics damping="2.0" friction="0.0"/>
  </joint>
</robot>
