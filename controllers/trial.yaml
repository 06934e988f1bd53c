# Pick-and-rotate trial timing and judging (dexgrasp_system.station.pick_and_rotate). Seconds, metres, radians.
approach_s: 3.0          # home -> pre-grasp (fingers opening)
grasp_s: 1.5             # pre-grasp -> grasp, along the approach
close_s: 1.0             # fingers close from open to the grasp's joints + squeeze
settle_s: 0.5            # hold before lifting
squeeze_rad: 0.2         # added to the flexion joints' targets, as in the grasp-trial protocols
squeeze_joints: [1, 2, 3, 5, 6, 7, 9, 10, 11, 13, 14, 15]
lift_s: 2.0
lift_height_m: 0.15      # H rises this far in W
rotate_s: 1.5            # each of: panda_joint7 +90 deg, then back through to -90 deg (twice this)
rotate_rad: 1.5708
success_min_lift_m: 0.05 # the object's centre must end at least this far above where it started ...
success_max_hand_distance_m: 0.20  # ... and within this of hand_root
