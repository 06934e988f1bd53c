<?xml version="1.0"?>
<!-- Allegro Hand v4, right. Written for dexgrasp_system from the published figures in
     shared/FACTS.md section 2 (Wonik allegro_hand_ros_v4 URDF, Drake Allegro model).
     Frames: hand_root (H, the wrist mount) carries palm_link 0.095 m along +z.
     The palm faces +x of palm_link; fingers flex (positive joints 1-3) towards +x of their links.
     Collision geometry is primitive: boxes for the palm and links, spheres for fingertips. Visuals are
     rounded stand-ins for the real hand's look (black capsules and palm, white fingertips); they give
     nothing to contact or kinematics.
     Approximations (not published): inertias are those of the collision primitives with the
     published masses; the thumb base box centre; the effort limit; the hand_root is massless. -->
<robot name="allegro_hand_right" xmlns:drake="http://drake.mit.edu">
  <link name="hand_root">
  </link>
  <link name="palm_link">
    <inertial><origin xyz="-0.0093 0 -0.0475" rpy="0 0 0"/><mass value="0.4154"/><inertia ixx="0.000754436" ixy="0" ixz="0" iyy="0.00037004" iyz="0" izz="0.000499645"/></inertial>
    <visual><origin xyz="-0.0093 0 -0.0475" rpy="0 0 0"/><geometry><box size="0.0408 0.0722 0.095"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <visual><origin xyz="-0.0093 0.0361 -0.0475" rpy="0 0 0"/><geometry><cylinder radius="0.0204" length="0.095"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual><visual><origin xyz="-0.0093 -0.0361 -0.0475" rpy="0 0 0"/><geometry><cylinder radius="0.0204" length="0.095"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="-0.0093 0 -0.0475" rpy="0 0 0"/><geometry><box size="0.0408 0.113 0.095"/></geometry></collision>
  </link>
  <joint name="hand_root_to_palm" type="fixed">
    <parent link="hand_root"/><child link="palm_link"/>
    <origin xyz="0 0 0.095" rpy="0 0 0"/>
  </joint>
  <!-- finger with base joint_0 -->
  <link name="link_0">
    <inertial><origin xyz="0 0 0.0082" rpy="0 0 0"/><mass value="0.0119"/><inertia ixx="1.01667e-06" ixy="0" ixz="0" iyy="6.47677e-07" iyz="0" izz="1.13091e-06"/></inertial>
    <visual><origin xyz="0 0 0.0082" rpy="0 0 0"/><geometry><drake:capsule radius="0.0118" length="0.0046"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="0 0 0.0082" rpy="0 0 0"/><geometry><box size="0.0196 0.0275 0.0164"/></geometry></collision>
  </link>
  <joint name="joint_0" type="revolute">
    <parent link="palm_link"/><child link="link_0"/>
    <origin xyz="0 0.0435 -0.001542" rpy="-0.0872665 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.47" upper="0.47" effort="10" velocity="7"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link_1">
    <inertial><origin xyz="0 0 0.027" rpy="0 0 0"/><mass value="0.065"/><inertia ixx="1.98914e-05" ixy="0" ixz="0" iyy="1.78759e-05" iyz="0" izz="6.17722e-06"/></inertial>
    <visual><origin xyz="0 0 0.027" rpy="0 0 0"/><geometry><drake:capsule radius="0.0118" length="0.0422"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="0 0 0.027" rpy="0 0 0"/><geometry><box size="0.0196 0.0275 0.054"/></geometry></collision>
  </link>
  <joint name="joint_1" type="revolute">
    <parent link="link_0"/><child link="link_1"/>
    <origin xyz="0 0 0.0164" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.196" upper="1.61" effort="10" velocity="7"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link_2">
    <inertial><origin xyz="0 0 0.0192" rpy="0 0 0"/><mass value="0.0355"/><inertia ixx="6.59948e-06" ixy="0" ixz="0" iyy="5.49871e-06" iyz="0" izz="3.37371e-06"/></inertial>
    <visual><origin xyz="0 0 0.0192" rpy="0 0 0"/><geometry><drake:capsule radius="0.0118" length="0.0266"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="0 0 0.0192" rpy="0 0 0"/><geometry><box size="0.0196 0.0275 0.0384"/></geometry></collision>
  </link>
  <joint name="joint_2" type="revolute">
    <parent link="link_1"/><child link="link_2"/>
    <origin xyz="0 0 0.054" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.174" upper="1.709" effort="10" velocity="7"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link_3">
    <inertial><origin xyz="0 0 0.01335" rpy="0 0 0"/><mass value="0.0096"/><inertia ixx="1.17531e-06" ixy="0" ixz="0" iyy="8.7764e-07" iyz="0" izz="9.12328e-07"/></inertial>
    <visual><origin xyz="0 0 0.01335" rpy="0 0 0"/><geometry><drake:capsule radius="0.0118" length="0.0149"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="0 0 0.01335" rpy="0 0 0"/><geometry><box size="0.0196 0.0275 0.0267"/></geometry></collision>
  </link>
  <joint name="joint_3" type="revolute">
    <parent link="link_2"/><child link="link_3"/>
    <origin xyz="0 0 0.0384" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.227" upper="1.618" effort="10" velocity="7"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link_3_tip">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.0168"/><inertia ixx="9.6768e-07" ixy="0" ixz="0" iyy="9.6768e-07" iyz="0" izz="9.6768e-07"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.012"/></geometry><material name="allegro_white"><color rgba="0.94 0.94 0.92 1"/></material></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.012"/></geometry></collision>
  </link>
  <joint name="joint_3_tip" type="fixed">
    <parent link="link_3"/><child link="link_3_tip"/>
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
  </joint>
  <!-- finger with base joint_4 -->
  <link name="link_4">
    <inertial><origin xyz="0 0 0.0082" rpy="0 0 0"/><mass value="0.0119"/><inertia ixx="1.01667e-06" ixy="0" ixz="0" iyy="6.47677e-07" iyz="0" izz="1.13091e-06"/></inertial>
    <visual><origin xyz="0 0 0.0082" rpy="0 0 0"/><geometry><drake:capsule radius="0.0118" length="0.0046"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="0 0 0.0082" rpy="0 0 0"/><geometry><box size="0.0196 0.0275 0.0164"/></geometry></collision>
  </link>
  <joint name="joint_4" type="revolute">
    <parent link="palm_link"/><child link="link_4"/>
    <origin xyz="0 0 0.0007" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.47" upper="0.47" effort="10" velocity="7"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link_5">
    <inertial><origin xyz="0 0 0.027" rpy="0 0 0"/><mass value="0.065"/><inertia ixx="1.98914e-05" ixy="0" ixz="0" iyy="1.78759e-05" iyz="0" izz="6.17722e-06"/></inertial>
    <visual><origin xyz="0 0 0.027" rpy="0 0 0"/><geometry><drake:capsule radius="0.0118" length="0.0422"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="0 0 0.027" rpy="0 0 0"/><geometry><box size="0.0196 0.0275 0.054"/></geometry></collision>
  </link>
  <joint name="joint_5" type="revolute">
    <parent link="link_4"/><child link="link_5"/>
    <origin xyz="0 0 0.0164" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.196" upper="1.61" effort="10" velocity="7"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link_6">
    <inertial><origin xyz="0 0 0.0192" rpy="0 0 0"/><mass value="0.0355"/><inertia ixx="6.59948e-06" ixy="0" ixz="0" iyy="5.49871e-06" iyz="0" izz="3.37371e-06"/></inertial>
    <visual><origin xyz="0 0 0.0192" rpy="0 0 0"/><geometry><drake:capsule radius="0.0118" length="0.0266"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="0 0 0.0192" rpy="0 0 0"/><geometry><box size="0.0196 0.0275 0.0384"/></geometry></collision>
  </link>
  <joint name="joint_6" type="revolute">
    <parent link="link_5"/><child link="link_6"/>
    <origin xyz="0 0 0.054" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.174" upper="1.709" effort="10" velocity="7"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link_7">
    <inertial><origin xyz="0 0 0.01335" rpy="0 0 0"/><mass value="0.0096"/><inertia ixx="1.17531e-06" ixy="0" ixz="0" iyy="8.7764e-07" iyz="0" izz="9.12328e-07"/></inertial>
    <visual><origin xyz="0 0 0.01335" rpy="0 0 0"/><geometry><drake:capsule radius="0.0118" length="0.0149"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="0 0 0.01335" rpy="0 0 0"/><geometry><box size="0.0196 0.0275 0.0267"/></geometry></collision>
  </link>
  <joint name="joint_7" type="revolute">
    <parent link="link_6"/><child link="link_7"/>
    <origin xyz="0 0 0.0384" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.227" upper="1.618" effort="10" velocity="7"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link_7_tip">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.0168"/><inertia ixx="9.6768e-07" ixy="0" ixz="0" iyy="9.6768e-07" iyz="0" izz="9.6768e-07"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.012"/></geometry><material name="allegro_white"><color rgba="0.94 0.94 0.92 1"/></material></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.012"/></geometry></collision>
  </link>
  <joint name="joint_7_tip" type="fixed">
    <parent link="link_7"/><child link="link_7_tip"/>
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
  </joint>
  <!-- finger with base joint_8 -->
  <link name="link_8">
    <inertial><origin xyz="0 0 0.0082" rpy="0 0 0"/><mass value="0.0119"/><inertia ixx="1.01667e-06" ixy="0" ixz="0" iyy="6.47677e-07" iyz="0" izz="1.13091e-06"/></inertial>
    <visual><origin xyz="0 0 0.0082" rpy="0 0 0"/><geometry><drake:capsule radius="0.0118" length="0.0046"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="0 0 0.0082" rpy="0 0 0"/><geometry><box size="0.0196 0.0275 0.0164"/></geometry></collision>
  </link>
  <joint name="joint_8" type="revolute">
    <parent link="palm_link"/><child link="link_8"/>
    <origin xyz="0 -0.0435 -0.001542" rpy="0.0872665 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.47" upper="0.47" effort="10" velocity="7"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link_9">
    <inertial><origin xyz="0 0 0.027" rpy="0 0 0"/><mass value="0.065"/><inertia ixx="1.98914e-05" ixy="0" ixz="0" iyy="1.78759e-05" iyz="0" izz="6.17722e-06"/></inertial>
    <visual><origin xyz="0 0 0.027" rpy="0 0 0"/><geometry><drake:capsule radius="0.0118" length="0.0422"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="0 0 0.027" rpy="0 0 0"/><geometry><box size="0.0196 0.0275 0.054"/></geometry></collision>
  </link>
  <joint name="joint_9" type="revolute">
    <parent link="link_8"/><child link="link_9"/>
    <origin xyz="0 0 0.0164" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.196" upper="1.61" effort="10" velocity="7"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link_10">
    <inertial><origin xyz="0 0 0.0192" rpy="0 0 0"/><mass value="0.0355"/><inertia ixx="6.59948e-06" ixy="0" ixz="0" iyy="5.49871e-06" iyz="0" izz="3.37371e-06"/></inertial>
    <visual><origin xyz="0 0 0.0192" rpy="0 0 0"/><geometry><drake:capsule radius="0.0118" length="0.0266"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="0 0 0.0192" rpy="0 0 0"/><geometry><box size="0.0196 0.0275 0.0384"/></geometry></collision>
  </link>
  <joint name="joint_10" type="revolute">
    <parent link="link_9"/><child link="link_10"/>
    <origin xyz="0 0 0.054" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.174" upper="1.709" effort="10" velocity="7"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link_11">
    <inertial><origin xyz="0 0 0.01335" rpy="0 0 0"/><mass value="0.0096"/><inertia ixx="1.17531e-06" ixy="0" ixz="0" iyy="8.7764e-07" iyz="0" izz="9.12328e-07"/></inertial>
    <visual><origin xyz="0 0 0.01335" rpy="0 0 0"/><geometry><drake:capsule radius="0.0118" length="0.0149"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="0 0 0.01335" rpy="0 0 0"/><geometry><box size="0.0196 0.0275 0.0267"/></geometry></collision>
  </link>
  <joint name="joint_11" type="revolute">
    <parent link="link_10"/><child link="link_11"/>
    <origin xyz="0 0 0.0384" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.227" upper="1.618" effort="10" velocity="7"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link_11_tip">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.0168"/><inertia ixx="9.6768e-07" ixy="0" ixz="0" iyy="9.6768e-07" iyz="0" izz="9.6768e-07"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.012"/></geometry><material name="allegro_white"><color rgba="0.94 0.94 0.92 1"/></material></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.012"/></geometry></collision>
  </link>
  <joint name="joint_11_tip" type="fixed">
    <parent link="link_11"/><child link="link_11_tip"/>
    <origin xyz="0 0 0.0267" rpy="0 0 0"/>
  </joint>
  <!-- thumb -->
  <link name="link_12">
    <inertial><origin xyz="-0.0179 0.009 0.0145" rpy="0 0 0"/><mass value="0.0176"/><inertia ixx="4.73183e-06" ixy="0" ixz="0" iyy="4.91611e-06" iyz="0" izz="3.57521e-06"/></inertial>
    <visual><origin xyz="-0.0179 0.009 0.0145" rpy="0 0 0"/><geometry><drake:ellipsoid a="0.01790" b="0.0170" c="0.02275"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="-0.0179 0.009 0.0145" rpy="0 0 0"/><geometry><box size="0.0358 0.034 0.0455"/></geometry></collision>
  </link>
  <joint name="joint_12" type="revolute">
    <parent link="palm_link"/><child link="link_12"/>
    <origin xyz="-0.0182 0.019333 -0.045987" rpy="0 -1.65806 -1.5708"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0.263" upper="1.396" effort="10" velocity="7"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link_13">
    <inertial><origin xyz="0 0 0.00885" rpy="0 0 0"/><mass value="0.0119"/><inertia ixx="1.06063e-06" ixy="0" ixz="0" iyy="6.91638e-07" iyz="0" izz="1.13091e-06"/></inertial>
    <visual><origin xyz="0 0 0.00885" rpy="0 0 0"/><geometry><drake:capsule radius="0.0118" length="0.0059"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="0 0 0.00885" rpy="0 0 0"/><geometry><box size="0.0196 0.0275 0.0177"/></geometry></collision>
  </link>
  <joint name="joint_13" type="revolute">
    <parent link="link_12"/><child link="link_13"/>
    <origin xyz="-0.027 0.005 0.0399" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-0.105" upper="1.163" effort="10" velocity="7"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link_14">
    <inertial><origin xyz="0 0 0.0257" rpy="0 0 0"/><mass value="0.038"/><inertia ixx="1.0761e-05" ixy="0" ixz="0" iyy="9.58271e-06" iyz="0" izz="3.6113e-06"/></inertial>
    <visual><origin xyz="0 0 0.0257" rpy="0 0 0"/><geometry><drake:capsule radius="0.0118" length="0.0396"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="0 0 0.0257" rpy="0 0 0"/><geometry><box size="0.0196 0.0275 0.0514"/></geometry></collision>
  </link>
  <joint name="joint_14" type="revolute">
    <parent link="link_13"/><child link="link_14"/>
    <origin xyz="0 0 0.0177" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.189" upper="1.644" effort="10" velocity="7"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link_15">
    <inertial><origin xyz="0 0 0.02115" rpy="0 0 0"/><mass value="0.0388"/><inertia ixx="8.23058e-06" ixy="0" ixz="0" iyy="7.02749e-06" iyz="0" izz="3.68733e-06"/></inertial>
    <visual><origin xyz="0 0 0.02115" rpy="0 0 0"/><geometry><drake:capsule radius="0.0118" length="0.0305"/></geometry><material name="allegro_black"><color rgba="0.08 0.08 0.09 1"/></material></visual>
    <collision><origin xyz="0 0 0.02115" rpy="0 0 0"/><geometry><box size="0.0196 0.0275 0.0423"/></geometry></collision>
  </link>
  <joint name="joint_15" type="revolute">
    <parent link="link_14"/><child link="link_15"/>
    <origin xyz="0 0 0.0514" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-0.162" upper="1.719" effort="10" velocity="7"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link_15_tip">
    <inertial><origin xyz="0 0 0" rpy="0 0 0"/><mass value="0.0168"/><inertia ixx="9.6768e-07" ixy="0" ixz="0" iyy="9.6768e-07" iyz="0" izz="9.6768e-07"/></inertial>
    <visual><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.012"/></geometry><material name="allegro_white"><color rgba="0.94 0.94 0.92 1"/></material></visual>
    <collision><origin xyz="0 0 0" rpy="0 0 0"/><geometry><sphere radius="0.012"/></geometry></collision>
  </link>
  <joint name="joint_15_tip" type="fixed">
    <parent link="link_15"/><child link="link_15_tip"/>
    <origin xyz="0 0 0.0423" rpy="0 0 0"/>
  </joint>
  <!-- Actuators: reflected rotor inertia, gear ratio 369 x rotor inertia 1e-6 kg m^2 (about 0.136 kg m^2),
       so the hand is stable at a millisecond-scale step. PD gains live in controllers/*.yaml. -->
  <transmission name="joint_0_trans"><type>transmission_interface/SimpleTransmission</type><joint name="joint_0"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="joint_0_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="1e-06"/><drake:gear_ratio value="369"/></actuator></transmission>
  <transmission name="joint_1_trans"><type>transmission_interface/SimpleTransmission</type><joint name="joint_1"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="joint_1_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="1e-06"/><drake:gear_ratio value="369"/></actuator></transmission>
  <transmission name="joint_2_trans"><type>transmission_interface/SimpleTransmission</type><joint name="joint_2"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="joint_2_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="1e-06"/><drake:gear_ratio value="369"/></actuator></transmission>
  <transmission name="joint_3_trans"><type>transmission_interface/SimpleTransmission</type><joint name="joint_3"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="joint_3_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="1e-06"/><drake:gear_ratio value="369"/></actuator></transmission>
  <transmission name="joint_4_trans"><type>transmission_interface/SimpleTransmission</type><joint name="joint_4"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="joint_4_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="1e-06"/><drake:gear_ratio value="369"/></actuator></transmission>
  <transmission name="joint_5_trans"><type>transmission_interface/SimpleTransmission</type><joint name="joint_5"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="joint_5_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="1e-06"/><drake:gear_ratio value="369"/></actuator></transmission>
  <transmission name="joint_6_trans"><type>transmission_interface/SimpleTransmission</type><joint name="joint_6"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="joint_6_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="1e-06"/><drake:gear_ratio value="369"/></actuator></transmission>
  <transmission name="joint_7_trans"><type>transmission_interface/SimpleTransmission</type><joint name="joint_7"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="joint_7_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="1e-06"/><drake:gear_ratio value="369"/></actuator></transmission>
  <transmission name="joint_8_trans"><type>transmission_interface/SimpleTransmission</type><joint name="joint_8"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="joint_8_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="1e-06"/><drake:gear_ratio value="369"/></actuator></transmission>
  <transmission name="joint_9_trans"><type>transmission_interface/SimpleTransmission</type><joint name="joint_9"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="joint_9_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="1e-06"/><drake:gear_ratio value="369"/></actuator></transmission>
  <transmission name="joint_10_trans"><type>transmission_interface/SimpleTransmission</type><joint name="joint_10"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="joint_10_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="1e-06"/><drake:gear_ratio value="369"/></actuator></transmission>
  <transmission name="joint_11_trans"><type>transmission_interface/SimpleTransmission</type><joint name="joint_11"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="joint_11_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="1e-06"/><drake:gear_ratio value="369"/></actuator></transmission>
  <transmission name="joint_12_trans"><type>transmission_interface/SimpleTransmission</type><joint name="joint_12"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="joint_12_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="1e-06"/><drake:gear_ratio value="369"/></actuator></transmission>
  <transmission name="joint_13_trans"><type>transmission_interface/SimpleTransmission</type><joint name="joint_13"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="joint_13_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="1e-06"/><drake:gear_ratio value="369"/></actuator></transmission>
  <transmission name="joint_14_trans"><type>transmission_interface/SimpleTransmission</type><joint name="joint_14"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="joint_14_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="1e-06"/><drake:gear_ratio value="369"/></actuator></transmission>
  <transmission name="joint_15_trans"><type>transmission_interface/SimpleTransmission</type><joint name="joint_15"><hardwareInterface>EffortJointInterface</hardwareInterface></joint><actuator name="joint_15_actuator"><mechanicalReduction>1</mechanicalReduction><drake:rotor_inertia value="1e-06"/><drake:gear_ratio value="369"/></actuator></transmission>
  <!-- Every hand link, so that models assembling the hand can filter it as one group. -->
  <drake:collision_filter_group name="hand_all">
    <drake:member link="hand_root"/>
    <drake:member link="palm_link"/>
    <drake:member link="link_0"/>
    <drake:member link="link_1"/>
    <drake:member link="link_2"/>
    <drake:member link="link_3"/>
    <drake:member link="link_4"/>
    <drake:member link="link_5"/>
    <drake:member link="link_6"/>
    <drake:member link="link_7"/>
    <drake:member link="link_8"/>
    <drake:member link="link_9"/>
    <drake:member link="link_10"/>
    <drake:member link="link_11"/>
    <drake:member link="link_12"/>
    <drake:member link="link_13"/>
    <drake:member link="link_14"/>
    <drake:member link="link_15"/>
    <drake:member link="link_3_tip"/>
    <drake:member link="link_7_tip"/>
    <drake:member link="link_11_tip"/>
    <drake:member link="link_15_tip"/>
  </drake:collision_filter_group>
  <!-- The palm and the finger bases overlap by construction near the knuckles: never collide them. -->
  <drake:collision_filter_group name="palm_and_bases">
    <drake:member link="palm_link"/>
    <drake:member link="link_0"/>
    <drake:member link="link_4"/>
    <drake:member link="link_8"/>
    <drake:member link="link_12"/>
    <drake:member link="link_13"/>
    <drake:ignored_collision_filter_group name="palm_and_bases"/>
  </drake:collision_filter_group>
</robot>
