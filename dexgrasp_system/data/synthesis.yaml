# Grasp synthesis by annealed energy optimisation, in the style of DexGraspNet (shared/FACTS.md §6).
# E = E_fc + w_dis E_dis + w_pen E_pen + w_spen E_spen + w_joints E_joints.
version: 2  # 2: penetration measured both ways (object points in the hand + hand points in the object)
batch_size: 128            # grasps optimised together
iterations: 2000           # DexGraspNet runs 6000 from far away; we start near the surface (init_*)
# The published schedules decay every 50 (step) and 30 (temperature) of 6000 steps; compressed here by
# the same factor (2000/6000) so that the annealing ends as cold as published.
num_contacts: 4            # contact points per hand, drawn from the fixed contact candidates
contact_switch_prob: 0.5   # per step and grasp, the chance to redraw one contact
w_dis: 100.0
w_pen: 100.0
w_spen: 10.0
w_joints: 1.0
step_size: 0.005           # RMSProp-style step on the normalised grasp
step_decay: 0.95           # x this ...
step_decay_every: 16       # ... every this many steps
rmsprop_mu: 0.98           # running average of squared gradients
starting_temperature: 18.0 # Metropolis acceptance temperature ...
temperature_decay: 0.95    # x this ...
temperature_decay_every: 10 # ... every this many steps
spen_threshold_m: 0.02     # hand keypoints of different fingers closer than this penetrate
init_standoff_m: [0.01, 0.04]  # the palm starts this far from a random surface point ...
init_angle_rad: 0.5236     # ... facing it to within pi/6
init_joint_noise_rad: 0.2  # joints start at a canonical open pose plus this noise
object_points: 256         # object surface points tested against the hand SDF (E_pen, exact, costly)
hand_points: 512           # hand surface points tested against the object SDF (E_pen, cheap, dense)
sdf_resolution: 64         # object SDF grid cells per axis (trilinear, torch grid_sample)
sdf_margin_m: 0.06         # the grid extends this far beyond the object's bounding box
# Filters on the final energies, before anything is simulated.
filter_fc: 0.3
filter_dis: 0.005          # m, summed over contacts
filter_pen: 0.001          # m, summed over penetrating points, both ways
