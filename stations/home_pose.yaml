# The robot's home pose: where every station (stations/*.yaml) starts, observes from and returns to, unless
# a station YAML sets q_home_panda / q_home_allegro itself. Radians, joints in the models' order
# (panda_joint1..7; the Allegro's joint_0..joint_15). The thumb's joint_12 is rotated in (0.6) so that the
# open hand clears the object on the approach.
q_home_panda: [0.0, -0.3, 0.0, -2.2, 0.0, 1.9, 0.785]
q_home_allegro: [0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.6, 0.0, 0.0, 0.0]
