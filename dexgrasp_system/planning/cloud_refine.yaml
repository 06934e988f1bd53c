# CR: refinement of planned grasps against the observed cloud and the support plane
# (planning/cloud_refine.py). Metres and radians. Version-bump when an energy or the optimiser changes.
version: 1
steps: 30                 # Adam steps, warm-started from the sample; the step sizes decay (cosine) to 0
lr_translation_m: 0.002   # Adam step size of the hand position (m): at most steps x this of motion
lr_rot6d: 0.02            # ... of the rotation's 6D representation (unitless; re-orthonormalised after)
lr_joints_rad: 0.02       # ... of the 16 joints
cloud_points: 512         # observed points tested against the hand SDF (a fixed subsample of the cloud)
hand_points: 256          # hand-surface points tested against the support plane
w_pen: 10.0               # summed depth (m) of observed points inside the hand
w_contact: 5.0            # per finger, the distance (m) beyond contact_tolerance_m from its nearest candidate to the cloud
contact_tolerance_m: 0.004
w_table: 10.0             # summed depth (m) of hand points closer to the support plane than table_clearance_m
table_clearance_m: 0.005
pregrasp_retreat_m: 0.08  # the pre-grasp: the same hand this far back along its approach (+x of H)
w_spen: 1.0               # finger-finger keypoints closer than spen_threshold_m (as grasp synthesis)
spen_threshold_m: 0.02 
w_joints: 10.0            # joint-limit violation (rad)
w_prox: 1.0               # (|t - t0| / prox_scale_m)^2: the sample's place is evidence too
prox_scale_m: 0.03
