# Joint PD gains of the simulated robot (N*m/rad and N*m*s/rad), applied by the plant's
# PD-controlled actuators (implicit in the SAP solver) on top of gravity compensation.
# panda: the joint-impedance gains of franka_ros's joint impedance example (Franka's own
#        controller also compensates gravity).
# allegro: Drake's Allegro example (shared/FACTS.md section 2): Kp 13.6, Kd 1.09; 1.6 x on the
#          thumb's first joint. Stable at a 1 ms step thanks to the reflected rotor inertia.
panda:
  kp: {panda_joint1: 600.0, panda_joint2: 600.0, panda_joint3: 600.0, panda_joint4: 600.0,
       panda_joint5: 250.0, panda_joint6: 150.0, panda_joint7: 50.0}
  kd: {panda_joint1: 50.0, panda_joint2: 50.0, panda_joint3: 50.0, panda_joint4: 20.0,
       panda_joint5: 20.0, panda_joint6: 20.0, panda_joint7: 10.0}
allegro:
  kp: {joint_0: 13.6, joint_1: 13.6, joint_2: 13.6, joint_3: 13.6,
       joint_4: 13.6, joint_5: 13.6, joint_6: 13.6, joint_7: 13.6,
       joint_8: 13.6, joint_9: 13.6, joint_10: 13.6, joint_11: 13.6,
       joint_12: 21.76, joint_13: 13.6, joint_14: 13.6, joint_15: 13.6}
  kd: {joint_0: 1.09, joint_1: 1.09, joint_2: 1.09, joint_3: 1.09,
       joint_4: 1.09, joint_5: 1.09, joint_6: 1.09, joint_7: 1.09,
       joint_8: 1.09, joint_9: 1.09, joint_10: 1.09, joint_11: 1.09,
       joint_12: 1.744, joint_13: 1.09, joint_14: 1.09, joint_15: 1.09}
