<?xml version="1.0"?>
<!-- The friction-ramp block of MODEL §7A: a rectangular acrylic block with a
     nylon sphere under each corner, set on the acrylic track. Written by hand;
     the block's size and the number of spheres were not published (assumed:
     40 x 30 x 10 mm, four 3 mm spheres). The slide's acceleration does not
     depend on them (Coulomb friction: a = g (sin θ − μ_k cos θ)).
     The spheres hang on one prismatic joint, `sphere_mount`, so that the
     engine's contact hooks (Coulomb stick/slip with μ_s, μ_k) act on them; the
     release scene drives it with zero stroke: the spheres are fixed. -->
<robot name="ramp_block">
  <material name="acrylic"><color rgba="0.6 0.8 0.95 0.8"/></material>
  <material name="nylon"><color rgba="0.95 0.95 0.9 1"/></material>
  <link name="block">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="0.01428"/>
      <inertia ixx="1.19e-06" ixy="0" ixz="0" iyy="2.023e-06" iyz="0" izz="2.975e-06"/>
    </inertial>
    <visual name="block">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.04 0.03 0.01"/></geometry>
      <material name="acrylic"/>
    </visual>
    <collision name="block">
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><box size="0.04 0.03 0.01"/></geometry>
    </collision>
  </link>
  <link name="spheres">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="6.50309679e-05"/>
      <inertia ixx="6.56162466e-09" ixy="0" ixz="0" iyy="1.46904957e-08" iyz="0" izz="2.11935924e-08"/>
    </inertial>
    <visual name="sphere_1">
      <origin xyz="-0.015 -0.01 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0015"/></geometry>
      <material name="nylon"/>
    </visual>
    <collision name="sphere_1">
      <origin xyz="-0.015 -0.01 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0015"/></geometry>
    </collision>
    <visual name="sphere_2">
      <origin xyz="-0.015 0.01 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0015"/></geometry>
      <material name="nylon"/>
    </visual>
    <collision name="sphere_2">
      <origin xyz="-0.015 0.01 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0015"/></geometry>
    </collision>
    <visual name="sphere_3">
      <origin xyz="0.015 -0.01 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0015"/></geometry>
      <material name="nylon"/>
    </visual>
    <collision name="sphere_3">
      <origin xyz="0.015 -0.01 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0015"/></geometry>
    </collision>
    <visual name="sphere_4">
      <origin xyz="0.015 0.01 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0015"/></geometry>
      <material name="nylon"/>
    </visual>
    <collision name="sphere_4">
      <origin xyz="0.015 0.01 0" rpy="0 0 0"/>
      <geometry><sphere radius="0.0015"/></geometry>
    </collision>
  </link>
  <joint name="sphere_mount" type="prismatic">
    <parent link="block"/>
    <child link="spheres"/>
    <origin xyz="0 0 -0.0065" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.001" upper="0.001" effort="1" velocity="1"/>
  </joint>
</robot>
