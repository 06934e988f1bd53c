# Mirrors DexDiffuser's published Isaac Gym validation (shared/FACTS.md section 4) as closely as
# Drake allows. Differences, and why:
# - Isaac Gym settles for 200 steps at 1/60 s and pushes for 50 steps (0.83 s) per direction; we
#   close for 0.5 s and push for 0.3 s per direction at a 2 ms step. With the published damping
#   (10 /s linear) an unheld object drifts 0.3 m/s x 0.3 s = 9 cm, far past the 2 cm threshold,
#   so the shorter push still separates held from unheld objects.
# - PhysX's damping is a velocity decay rate c; we apply it as the free joint's damping: force -m c v,
#   torque -I_mean c w (I_mean the mean principal inertia), treated implicitly by SAP.
# - The object's density is not published (Isaac Gym's default is 1000 kg/m^3, used here).
# - A 5 ms step (Drake's Allegro example uses 10 ms): the sanity grasps give the same outcomes as at
#   2 ms, 2.4x faster.
# - No rotation bound and no penetration cap: the published criterion is displacement only.
name: dexdiffuser
version: 1
time_step: 0.005
contact_model: point
discrete_contact_approximation: sap
friction: 10.0
point_contact_stiffness: 20000.0
hunt_crossley_dissipation: 1.0
object_mass: density
object_density_kg_m3: 1000.0
hand_gains: controllers/sim_gains.yaml  # the hand's PD gains (its allegro table), as the station uses them
squeeze_rad: 0.2
squeeze_joints: [1, 2, 3, 5, 6, 7, 9, 10, 11, 13, 14, 15]
preshape_open_rad: 0.1
close_duration_s: 0.5
lost_during_closing_m: 0.05  # the published protocol only measures after settling; this catches objects flung away
disturbance: force_per_volume
disturbance_magnitude: 3000.0  # N/m^3: 0.6 x 5000 x volume, as published
directions: ["+x", "-x", "+y", "-y", "+z", "-z"]
direction_duration_s: 0.3
linear_damping_per_s: 10.0
angular_damping_per_s: 100.0
max_displacement_m: 0.02
max_rotation_rad: null
max_initial_penetration_m: null
stop_at_first_failure: true
