<?xml version="1.0"?>
<!-- Adapter plate between the Panda flange (panda_link8) and the Allegro wrist (hand_root).
     Not a published part: a 0.02 m thick aluminium disc of radius 0.045 m and 0.1 kg.
     Frames: allegro_mount is welded to panda_link8 with the identity; allegro_mount_tool is the
     hand side, 0.02 m along +z and turned -pi/4 about z, the same yaw that Franka uses for its own
     gripper. Welding hand_root to allegro_mount_tool therefore gives
       X_8H = RigidTransform(RollPitchYaw(0, 0, -pi/4), [0, 0, 0.02]),
     so the fingers point along the flange's +z and the palm normal (+x of the hand) lies along
     Franka's gripper x axis. -->
<robot name="allegro_mount" xmlns:drake="http://drake.mit.edu">
  <link name="allegro_mount">
    <inertial><origin xyz="0 0 0.01" rpy="0 0 0"/><mass value="0.1"/>
      <inertia ixx="5.4e-05" ixy="0" ixz="0" iyy="5.4e-05" iyz="0" izz="0.000101"/></inertial>
    <visual><origin xyz="0 0 0.01" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.02"/></geometry>
      <material name="anodised"><color rgba="0.3 0.3 0.35 1"/></material></visual>
    <collision><origin xyz="0 0 0.01" rpy="0 0 0"/><geometry><cylinder radius="0.045" length="0.02"/></geometry></collision>
  </link>
  <link name="allegro_mount_tool"/>
  <joint name="allegro_mount_to_tool" type="fixed">
    <parent link="allegro_mount"/><child link="allegro_mount_tool"/>
    <origin xyz="0 0 0.02" rpy="0 0 -0.785398163397448"/>
  </joint>
</robot>
