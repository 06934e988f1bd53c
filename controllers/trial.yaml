# Pick-and-rotate trial timing and judging (dexgrasp_system.station.supervisor / trial_motion).
# Seconds, metres, radians. Schema and checks: dexgrasp_system.station.trial_motion.TrialConfig.
# Motion phases, in order:
to_above_s: 2.0          # start (home) -> a waypoint above the pre-grasp, joint space (fingers opening)
approach_s: 1.5          # above -> pre-grasp, joint space
grasp_s: 1.5             # pre-grasp -> grasp along a straight line of H (approach_waypoints IK waypoints)
preclose_s: 0.4          # at the grasp, the fingers go from the (wider) approach hand to the grasp trial's
                         # preshape, where that trial starts them (controllers/ik.yaml, approach_min_open_rad)
close_s: 1.0             # then they close: from the preshape to the closing target, then hold
close_ramp_s: 0.1        # ... the target moves there in this time (the grasp trial steps it)
# The closing target and preshape are the grasp trial's (Protocol.closing_targets of this protocol:
# the grasp's joints + squeeze_rad on its squeeze_joints, clipped to the joint limits).
closing_protocol: strict
settle_s: 0.5            # hold before lifting
lift_s: 2.0
lift_height_m: 0.20      # H rises this far in W, along a straight vertical line
carry_s: 2.0             # lift -> the carry pose, joint space
# The carry pose (panda_joint1..7): H about 0.55 m above the table in front of the robot, palm down.
# Joint 7 keeps the lift's angle instead, clipped to +-(2.8973 - rotate_rad) so the rotation stays in limits.
carry_q_panda: [0.0, -0.2, 0.0, -1.9, 0.0, 1.7, 0.785]
rotate_s: 1.5            # each of: panda_joint7 +90 deg, then back through to -90 deg (twice this)
rotate_rad: 1.5708
hold_s: 0.5              # hold after the rotation, then judge
# Motion planning.
above_clearance_m: 0.10  # the waypoint above the pre-grasp: H raised this far in W
approach_waypoints: 5    # segments of the pre-grasp -> grasp line (IK at each inner point)
lift_waypoints: 4        # segments of the lift line
max_waypoint_step_rad: 0.5  # a larger joint change between waypoints is an IK branch change: rejected
# Supervision.
observe_timeout_s: 2.0   # wait this long for a non-empty camera cloud
tick_s: 0.01             # the supervisor's (and planner system's) update period
max_tracking_error_rad: 0.4  # |q_measured - q_commanded| beyond this aborts the trial (the lag of a 1 rad/s
                         # joint-7 rotation is about 0.2 rad) ...
table_clearance_m: 0.03  # ... as "collision with the table" if a hand body is this close to it
# Judging (GroundTruthJudge): the object's centre must end at least this far above where it started ...
success_min_lift_m: 0.05
success_max_hand_distance_m: 0.20  # ... and its nearest surface point within this of hand_root
