# The project's own, stricter grasp-trial protocol. Never tune it to raise a number: change it
# only in a commit that says why, and bump `version`.
name: strict
version: 1
time_step: 0.005  # s, plant discrete step (SAP); sanity outcomes equal those at 2 ms, 2.4x faster
contact_model: point
discrete_contact_approximation: sap
friction: 1.0  # Coulomb coefficient on hand and object surfaces (static = dynamic)
point_contact_stiffness: 20000.0  # N/m on each side (1e4 N/m combined, as Drake's Allegro example)
hunt_crossley_dissipation: 1.0  # s/m
object_mass: real  # the object's own mass (spec mass or density x volume)
object_density_kg_m3: 500.0  # unused when object_mass is real
hand_gains: controllers/sim_gains.yaml  # the hand's PD gains (its allegro table), as the station uses them
squeeze_rad: 0.2  # added to the grasp's joints on squeeze_joints for the PD targets
squeeze_joints: [1, 2, 3, 5, 6, 7, 9, 10, 11, 13, 14, 15]  # flexion joints, by Allegro index
preshape_open_rad: 0.1  # the hand starts this much more open than the grasp on squeeze_joints
close_duration_s: 0.5
lost_during_closing_m: 0.05  # closing may pull the object into the palm; farther than this, it was flung away
disturbance: acceleration  # acceleration: mass x magnitude; force_per_volume: volume x magnitude
disturbance_magnitude: 9.81  # m/s^2
directions: ["+x", "-x", "+y", "-y", "+z", "-z"]  # axes of the object frame M at the start
direction_duration_s: 0.3
linear_damping_per_s: 0.0  # velocity decay rate applied to the object (Isaac-Gym style damping)
angular_damping_per_s: 0.0
max_displacement_m: 0.02  # success: the object stays within this in every direction ...
max_rotation_rad: 0.5  # ... and turns less than this
max_initial_penetration_m: 0.005  # grasps whose hand starts deeper than this inside the object fail
stop_at_first_failure: true
