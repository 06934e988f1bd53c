<?xml version="1.0"?>
<!-- Franka Emika Panda arm, written for dexgrasp_system from the published figures in
     shared/FACTS.md section 1 (franka_description panda_arm URDF, franka_ros joint_limits.yaml).
     Kinematics, limits, efforts, velocities and masses are published values. Approximations (not
     published): centres of mass and inertias (solid cylinders of radius 0.06 m along each link), and
     the collision spheres (radius 0.05 to 0.08 m along each link). panda_link8 is the flange. -->
<robot name="panda" xmlns:drake="http://drake.mit.edu">
  <link name="panda_link0">
    <inertial><origin xyz="-0.04 0 0.06" rpy="0 0 0"/><mass value="2.92"/><inertia ixx="0.00739733" ixy="0" ixz="0" iyy="0.00739733" iyz="0" izz="0.005256"/></inertial>
    <visual><origin xyz="0 0 0.05" rpy="0 0 0"/><geometry><sphere radius="0.08"/></geometry><material name="panda_white_0"><color rgba="0.95 0.95 0.95 1"/></material></visual>
    <collision name="panda_link0_sphere0"><origin xyz="0 0 0.05" rpy="0 0 0"/><geometry><sphere radius="0.08"/></geometry></collision>
    <visual><origin xyz="-0.08 0 0.05" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry><material name="panda_white_0"><color rgba="0.95 0.95 0.95 1"/></material></visual>
    <collision name="panda_link0_sphere1"><origin xyz="-0.08 0 0.05" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
  </link>
  <link name="panda_link1">
    <inertial><origin xyz="0 -0.03 -0.1" rpy="0 0 0"/><mass value="2.74"/><inertia ixx="0.0115993" ixy="0" ixz="0" iyy="0.0115993" iyz="0" izz="0.004932"/></inertial>
    <visual><origin xyz="0 0 -0.16" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry><material name="panda_white_1"><color rgba="0.85 0.85 0.88 1"/></material></visual>
    <collision name="panda_link1_sphere0"><origin xyz="0 0 -0.16" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
    <visual><origin xyz="0 0 -0.06" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry><material name="panda_white_1"><color rgba="0.85 0.85 0.88 1"/></material></visual>
    <collision name="panda_link1_sphere1"><origin xyz="0 0 -0.06" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
  </link>
  <link name="panda_link2">
    <inertial><origin xyz="0 -0.07 0.03" rpy="0 0 0"/><mass value="2.74"/><inertia ixx="0.0076035" ixy="0" ixz="0" iyy="0.004932" iyz="0" izz="0.0076035"/></inertial>
    <visual><origin xyz="0 0 0.03" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry><material name="panda_white_2"><color rgba="0.95 0.95 0.95 1"/></material></visual>
    <collision name="panda_link2_sphere0"><origin xyz="0 0 0.03" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
    <visual><origin xyz="0 -0.08 0" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry><material name="panda_white_2"><color rgba="0.95 0.95 0.95 1"/></material></visual>
    <collision name="panda_link2_sphere1"><origin xyz="0 -0.08 0" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
    <visual><origin xyz="0 -0.15 0" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry><material name="panda_white_2"><color rgba="0.95 0.95 0.95 1"/></material></visual>
    <collision name="panda_link2_sphere2"><origin xyz="0 -0.15 0" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
  </link>
  <link name="panda_link3">
    <inertial><origin xyz="0.04 0.02 -0.07" rpy="0 0 0"/><mass value="2.38"/><inertia ixx="0.0066045" ixy="0" ixz="0" iyy="0.0066045" iyz="0" izz="0.004284"/></inertial>
    <visual><origin xyz="0 0 -0.12" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry><material name="panda_white_3"><color rgba="0.85 0.85 0.88 1"/></material></visual>
    <collision name="panda_link3_sphere0"><origin xyz="0 0 -0.12" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
    <visual><origin xyz="0 0 -0.05" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry><material name="panda_white_3"><color rgba="0.85 0.85 0.88 1"/></material></visual>
    <collision name="panda_link3_sphere1"><origin xyz="0 0 -0.05" rpy="0 0 0"/><geometry><sphere radius="0.06"/></geometry></collision>
    <visual><origin xyz="0.08 0 0" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry><material name="panda_white_3"><color rgba="0.85 0.85 0.88 1"/></material></visual>
    <collision name="panda_link3_sphere2"><origin xyz="0.08 0 0" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry></collision>
  </link>
  <link name="panda_link4">
    <inertial><origin xyz="-0.04 0.04 0.03" rpy="0 0 0"/><mass value="2.38"/><inertia ixx="0.0066045" ixy="0" ixz="0" iyy="0.004284" iyz="0" izz="0.0066045"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry><material name="panda_white_4"><color rgba="0.95 0.95 0.95 1"/></material></visual>
    <collision name="panda_link4_sphere0"><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry></collision>
    <visual><origin xyz="-0.04 0.06 0" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry><material name="panda_white_4"><color rgba="0.95 0.95 0.95 1"/></material></visual>
    <collision name="panda_link4_sphere1"><origin xyz="-0.04 0.06 0" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry></collision>
    <visual><origin xyz="-0.08 0.1 0" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry><material name="panda_white_4"><color rgba="0.95 0.95 0.95 1"/></material></visual>
    <collision name="panda_link4_sphere2"><origin xyz="-0.08 0.1 0" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry></collision>
  </link>
  <link name="panda_link5">
    <inertial><origin xyz="0 0.04 -0.11" rpy="0 0 0"/><mass value="2.74"/><inertia ixx="0.0179013" ixy="0" ixz="0" iyy="0.0179013" iyz="0" izz="0.004932"/></inertial>
    <visual><origin xyz="0 0 -0.24" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry><material name="panda_white_5"><color rgba="0.85 0.85 0.88 1"/></material></visual>
    <collision name="panda_link5_sphere0"><origin xyz="0 0 -0.24" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry></collision>
    <visual><origin xyz="0 0.03 -0.16" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry><material name="panda_white_5"><color rgba="0.85 0.85 0.88 1"/></material></visual>
    <collision name="panda_link5_sphere1"><origin xyz="0 0.03 -0.16" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
    <visual><origin xyz="0 0.07 -0.08" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry><material name="panda_white_5"><color rgba="0.85 0.85 0.88 1"/></material></visual>
    <collision name="panda_link5_sphere2"><origin xyz="0 0.07 -0.08" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
  </link>
  <link name="panda_link6">
    <inertial><origin xyz="0.04 -0.01 0.01" rpy="0 0 0"/><mass value="1.55"/><inertia ixx="0.00279" ixy="0" ixz="0" iyy="0.003255" iyz="0" izz="0.003255"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry><material name="panda_white_6"><color rgba="0.95 0.95 0.95 1"/></material></visual>
    <collision name="panda_link6_sphere0"><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.055"/></geometry></collision>
    <visual><origin xyz="0.08 0 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry><material name="panda_white_6"><color rgba="0.95 0.95 0.95 1"/></material></visual>
    <collision name="panda_link6_sphere1"><origin xyz="0.08 0 0" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
  </link>
  <link name="panda_link7">
    <inertial><origin xyz="0.01 0.01 0.08" rpy="0 0 0"/><mass value="0.54"/><inertia ixx="0.000936" ixy="0" ixz="0" iyy="0.000936" iyz="0" izz="0.000972"/></inertial>
    <visual><origin xyz="0 0 0.06" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry><material name="panda_white_7"><color rgba="0.85 0.85 0.88 1"/></material></visual>
    <collision name="panda_link7_sphere0"><origin xyz="0 0 0.06" rpy="0 0 0"/><geometry><sphere radius="0.05"/></geometry></collision>
  </link>
  <link name="panda_link8"/>
  <joint name="panda_joint1" type="revolute">
    <parent link="panda_link0"/><child link="panda_link1"/>
    <origin xyz="0 0 0.333" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="panda_joint2" type="revolute">
    <parent link="panda_link1"/><child link="panda_link2"/>
    <origin xyz="0 0 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-1.7628" upper="1.7628" effort="87" velocity="2.175"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="panda_joint3" type="revolute">
    <parent link="panda_link2"/><child link="panda_link3"/>
    <origin xyz="0 -0.316 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="87" velocity="2.175"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="panda_joint4" type="revolute">
    <parent link="panda_link3"/><child link="panda_link4"/>
    <origin xyz="0.0825 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-3.0718" upper="-0.0698" effort="87" velocity="2.175"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="panda_joint5" type="revolute">
    <parent link="panda_link4"/><child link="panda_link5"/>
    <origin xyz="-0.0825 0.384 0" rpy="-1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="panda_joint6" type="revolute">
    <parent link="panda_link5"/><child link="panda_link6"/>
    <origin xyz="0 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-0.0175" upper="3.7525" effort="12" velocity="2.61"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="panda_joint7" type="revolute">
    <parent link="panda_link6"/><child link="panda_link7"/>
    <origin xyz="0.088 0 0" rpy="1.5707963267948966 0 0"/><axis xyz="0 0 1"/>
    <limit lower="-2.8973" upper="2.8973" effort="12" velocity="2.61"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <joint name="panda_joint8" type="fixed"><parent link="panda_link7"/><child link="panda_link8"/>
    <origin xyz="0 0 0.107" rpy="0 0 0"/></joint>
  <!-- Actuators: gear ratio 100; rotor inertias chosen so that the reflected inertia
       (rotor inertia x gear ratio^2) equals the published 0.606/0.462/0.206 kg m^2. -->
  <transmission name="panda_joint1_trans"><type>transmission_interface/SimpleTransmission</type><joint name="panda_joint1"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="panda_joint1_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="6.06e-05"/><drake:gear_ratio value="100"/></actuator></transmission>
  <transmission name="panda_joint2_trans"><type>transmission_interface/SimpleTransmission</type><joint name="panda_joint2"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="panda_joint2_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="6.06e-05"/><drake:gear_ratio value="100"/></actuator></transmission>
  <transmission name="panda_joint3_trans"><type>transmission_interface/SimpleTransmission</type><joint name="panda_joint3"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="panda_joint3_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="4.62e-05"/><drake:gear_ratio value="100"/></actuator></transmission>
  <transmission name="panda_joint4_trans"><type>transmission_interface/SimpleTransmission</type><joint name="panda_joint4"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="panda_joint4_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="4.62e-05"/><drake:gear_ratio value="100"/></actuator></transmission>
  <transmission name="panda_joint5_trans"><type>transmission_interface/SimpleTransmission</type><joint name="panda_joint5"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="panda_joint5_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="2.06e-05"/><drake:gear_ratio value="100"/></actuator></transmission>
  <transmission name="panda_joint6_trans"><type>transmission_interface/SimpleTransmission</type><joint name="panda_joint6"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="panda_joint6_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="2.06e-05"/><drake:gear_ratio value="100"/></actuator></transmission>
  <transmission name="panda_joint7_trans"><type>transmission_interface/SimpleTransmission</type><joint name="panda_joint7"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="panda_joint7_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="2.06e-05"/><drake:gear_ratio value="100"/></actuator></transmission>
  <!-- Self-collision: links within two joints of each other overlap by construction. -->
  <drake:collision_filter_group name="links_0_to_2">
    <drake:member link="panda_link0"/>
    <drake:member link="panda_link1"/>
    <drake:member link="panda_link2"/>
    <drake:ignored_collision_filter_group name="links_0_to_2"/>
  </drake:collision_filter_group>
  <drake:collision_filter_group name="links_1_to_3">
    <drake:member link="panda_link1"/>
    <drake:member link="panda_link2"/>
    <drake:member link="panda_link3"/>
    <drake:ignored_collision_filter_group name="links_1_to_3"/>
  </drake:collision_filter_group>
  <drake:collision_filter_group name="links_2_to_4">
    <drake:member link="panda_link2"/>
    <drake:member link="panda_link3"/>
    <drake:member link="panda_link4"/>
    <drake:ignored_collision_filter_group name="links_2_to_4"/>
  </drake:collision_filter_group>
  <drake:collision_filter_group name="links_3_to_5">
    <drake:member link="panda_link3"/>
    <drake:member link="panda_link4"/>
    <drake:member link="panda_link5"/>
    <drake:ignored_collision_filter_group name="links_3_to_5"/>
  </drake:collision_filter_group>
  <drake:collision_filter_group name="links_4_to_6">
    <drake:member link="panda_link4"/>
    <drake:member link="panda_link5"/>
    <drake:member link="panda_link6"/>
    <drake:ignored_collision_filter_group name="links_4_to_6"/>
  </drake:collision_filter_group>
  <drake:collision_filter_group name="links_5_to_7">
    <drake:member link="panda_link5"/>
    <drake:member link="panda_link6"/>
    <drake:member link="panda_link7"/>
    <drake:ignored_collision_filter_group name="links_5_to_7"/>
  </drake:collision_filter_group>
  <drake:collision_filter_group name="links_6_to_8">
    <drake:member link="panda_link6"/>
    <drake:member link="panda_link7"/>
    <drake:member link="panda_link8"/>
    <drake:ignored_collision_filter_group name="links_6_to_8"/>
  </drake:collision_filter_group>
  <drake:collision_filter_group name="wrist">
    <drake:member link="panda_link6"/>
    <drake:member link="panda_link7"/>
    <drake:member link="panda_link8"/>
  </drake:collision_filter_group>
</robot>
